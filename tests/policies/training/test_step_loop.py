"""assistron.policies.training.train.StepLoop: the training step loop both flow-matching
trainers (the embedded policy's and the state prior's) run."""

from __future__ import annotations

import json
import time

import torch

from assistron.policies.training.train import Progress, StepLoop, TrainConfig, make_optimizer


def _loop(tmp_path, tcfg, saves, validate=None):
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 1)
    x, y = torch.randn(64, 3), torch.randn(64, 1)
    opt = make_optimizer(model, tcfg, lambda n, p: p.ndim < 2)
    return StepLoop(
        model,
        tcfg,
        opt,
        torch.Generator().manual_seed(0),
        len(x),
        draw=lambda idx, g: (x[idx], y[idx]),
        loss=lambda b, g: torch.mean((model(b[0]) - b[1]) ** 2),
        lr=lambda step: tcfg.lr,
        validate=validate,
        val_every=2,
        log_path=tmp_path / "log.jsonl",
        save=lambda: saves.append(1),
        save_last_step=True,
    )


def test_step_loop_logs_validates_saves_and_keeps_to_its_budget(tmp_path):
    tcfg = TrainConfig(steps=5, batch_size=8, lr=0.05, log_every=2, save_every=2)
    saves: list[int] = []
    loop = _loop(tmp_path, tcfg, saves, validate=lambda: 0.5)
    assert [g["weight_decay"] for g in loop.opt.param_groups] == [tcfg.weight_decay, 0.0]
    progress = Progress()
    assert loop.run(progress, time.time()) is False
    assert progress.step == 5 and len(saves) == 3  # steps 2 and 4, and the last
    logged = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in logged] == [1, 2, 4, 5] == [r["step"] for r in progress.history]
    assert [r.get("val_loss") for r in logged] == [None, 0.5, 0.5, 0.5]
    spent = TrainConfig(steps=5, max_minutes=1.0)
    out = Progress()
    assert _loop(tmp_path, spent, []).run(out, time.time() - 120.0) is True and out.step == 0
