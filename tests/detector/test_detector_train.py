"""Training: paper defaults, augmentations, a tiny run that learns the synthetic task, CLI."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from assistron.detector.evaluate import evaluate_detector
from assistron.detector.train import TrainConfig, build_augmentation, train_detector
from assistron.testing.detector import make_synthetic_episodes


def test_paper_defaults() -> None:
    c = TrainConfig()
    assert (c.lr, c.weight_decay, c.batch_size, c.epochs) == (1e-4, 1e-4, 32, 10)
    assert c.augment
    with pytest.raises(ValueError, match="image_size"):
        TrainConfig(image_size=8)


def test_augmentation_output() -> None:
    torch.manual_seed(0)
    aug = build_augmentation(32)
    img = torch.randint(0, 256, (3, 40, 40), dtype=torch.uint8)
    outs = [aug(img) for _ in range(4)]
    for o in outs:
        assert o.shape == (3, 32, 32) and o.dtype == torch.float32
        assert 0.0 <= float(o.min()) and float(o.max()) <= 1.0
    assert not torch.allclose(outs[0], outs[1])  # random


def test_tiny_training_learns_synthetic_task(tmp_path: Path) -> None:
    train = make_synthetic_episodes(8, seed=0, size=32)
    test = make_synthetic_episodes(3, seed=100, size=32)
    cfg = TrainConfig(lr=1e-3, batch_size=16, image_size=32, epochs=2, max_steps=12, seed=0)
    log = tmp_path / "log.jsonl"
    det, report = train_detector(train, cfg, "dual", log_path=log, progress=False)
    assert [h["net"] for h in report["history"]] == ["close", "open"]
    assert report["data"]["close"]["positives"] > 0 and report["data"]["open"]["positives"] > 0
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert lines and all(x["variant"] == "dual" and "loss" in x for x in lines)
    r = evaluate_detector(det, test)
    base = r["overall"]["positives"] / r["overall"]["n"]
    assert r["overall"]["ap"] > base + 0.25  # chance AP = positive rate
    assert r["overall"]["accuracy"] > max(base, 1 - base) + 0.1  # beats the majority class
    for k in ("close", "open"):
        assert r[k]["ap"] > r[k]["positives"] / r[k]["n"]


def test_training_without_positives_fails_clearly() -> None:
    still = {"wrist": np.zeros((40, 32, 32, 3), np.uint8), "gripper": np.zeros(40), "fps": 15}
    with pytest.raises(ValueError, match="dataset is empty"):
        train_detector([still], TrainConfig(image_size=32, max_steps=1), "dual", progress=False)
    with pytest.raises(ValueError, match="no positive frames"):
        train_detector([still], TrainConfig(image_size=32, max_steps=1), "unified", progress=False)
    with pytest.raises(ValueError, match="variant"):
        train_detector([still], TrainConfig(image_size=32), "triple", progress=False)  # type: ignore[arg-type]


def _cli(argv: list[str]) -> int:
    from assistron.detector.cli import register

    parser = argparse.ArgumentParser(prog="assistron")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_cli_train_and_eval(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "det.pt"
    common = ["--synthetic", "4", "--threads", "1", "--no-progress"]
    rc = _cli(
        [
            "detector",
            "train",
            *common,
            "--variant",
            "unified",
            "--max-steps",
            "1",
            "--image-size",
            "32",
            "--out",
            str(out),
            "--report",
            str(tmp_path / "tr.json"),
        ]
    )
    assert rc == 0 and out.is_file()
    rep = json.loads((tmp_path / "tr.json").read_text())
    assert rep["split"]["test_ids"] and set(rep["split"]["test_ids"]).isdisjoint(
        rep["split"]["train_ids"]
    )
    rc = _cli(
        [
            "detector",
            "eval",
            *common,
            "--detector",
            str(out),
            "--report",
            str(tmp_path / "ev.json"),
            "--plot",
            str(tmp_path / "p.png"),
        ]
    )
    assert rc == 0 and (tmp_path / "p.png").stat().st_size > 1000
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert ev["episodes"] == rep["split"]["test_ids"]
    assert 0.0 <= ev["overall"]["accuracy"] <= 1.0 and "close" in ev and "open" in ev
    with pytest.raises(ValueError, match="--synthetic N"):
        _cli(["detector", "train", "--no-progress"])
    with pytest.raises(FileNotFoundError, match="--weights"):
        _cli(["detector", "train", *common, "--weights", str(tmp_path / "no.pth")])
    with pytest.raises(ValueError, match="trained on"):
        _cli(["detector", "eval", "--synthetic", "5", "--detector", str(out), "--no-progress"])
