"""Flow-matching training of the embedded policy (CPU-friendly, resumable).

Loss (paper Appendix "Preliminary: Flow Matching", CFM objective): sample ``t`` as pi0 does,
``a_t = t a1 + (1-t) eps``, target ``v = a1 - eps``, mean squared error over the whole
(H, 32) chunk. pi0 draws its noise level from Beta(1.5, 1) in openpi's time ``s`` (1 = noise),
emphasising noisy times; in the paper convention that is ``t = 1 - (0.001 + 0.999 s)``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from assistron.core.flow import conditional_path
from assistron.policies.embedded.config import EmbeddedPolicyConfig
from assistron.policies.embedded.model import EmbeddedFlowModel, count_parameters
from assistron.policies.embedded.policy import (
    EmbeddedPolicy,
    load_checkpoint,
    policy_from_checkpoint,
)
from assistron.policies.training.data import ChunkDataset, Episode, split_episodes

_log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Optimisation settings (AdamW + warmup/cosine, as pi0 fine-tuning uses)."""

    steps: int = 20_000
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    min_lr_ratio: float = 0.1
    grad_clip: float = 1.0
    augment_shift: int = 4
    time_beta: tuple[float, float] = (1.5, 1.0)
    val_fraction: float = 0.1
    log_every: int = 50
    save_every: int = 500
    seed: int = 0
    num_threads: int = 2
    max_minutes: float | None = None  # wall-clock budget of this call: save and stop when spent
    paraphrases: bool = False  # augment prompts with each SubTask.train_phrases
    init_from: str | None = None  # fine-tune: start from this checkpoint's weights and stats


def sample_time(
    batch: int, beta: Sequence[float] = (1.5, 1.0), generator: torch.Generator | None = None
) -> Tensor:
    """pi0's noise-level distribution in the paper convention: ``t = 1 - (0.001 + 0.999 s)``,
    ``s ~ Beta(a, b)``; ``t`` lies in [0, 0.999] and favours noisy (small) ``t``."""
    a, b = float(beta[0]), float(beta[1])
    if b == 1.0:  # Beta(a, 1) has CDF s^a: inverse-CDF sampling, reproducible with `generator`
        s = torch.rand(batch, generator=generator) ** (1.0 / a)
    else:
        s = torch.distributions.Beta(a, b).sample((batch,))
    return 1.0 - (0.001 + 0.999 * s)


def flow_matching_loss(
    model: EmbeddedFlowModel,
    batch: dict[str, Any],
    generator: torch.Generator | None = None,
    beta: Sequence[float] = (1.5, 1.0),
) -> Tensor:
    """Conditional flow-matching loss ``E ||v(a_t, t) - (a1 - eps)||^2`` over the chunk."""
    a1 = batch["actions"]
    b = a1.shape[0]
    eps = torch.randn(a1.shape, generator=generator)
    t = sample_time(b, beta, generator)
    a_t, target = conditional_path(a1, eps, t[:, None, None])
    features = model.encode(batch["images"], batch["state"], batch["text"])
    v = model.velocity(features, a_t, t)
    return torch.mean((v - target) ** 2)


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Linear warmup then cosine decay to ``min_lr_ratio * lr``."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
    cos = 0.5 * (1.0 + math.cos(math.pi * progress))
    return cfg.lr * (cfg.min_lr_ratio + (1.0 - cfg.min_lr_ratio) * cos)


@torch.no_grad()
def evaluate_loss(
    model: EmbeddedFlowModel,
    data: ChunkDataset,
    batch_size: int = 256,
    seed: int = 1234,
    beta: Sequence[float] = (1.5, 1.0),
    max_frames: int | None = 2048,
) -> float:
    """Flow-matching loss on ``data`` (at most ``max_frames`` evenly spaced frames) with fixed
    noise, so that calls are comparable."""
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    total, count = 0.0, 0
    frames = torch.arange(len(data))
    if max_frames is not None and len(data) > max_frames:
        frames = torch.linspace(0, len(data) - 1, max_frames).round().long()
    for start in range(0, len(frames), batch_size):
        idx = frames[start : start + batch_size]
        loss = flow_matching_loss(model, data.batch(idx), gen, beta)
        total += float(loss) * len(idx)
        count += len(idx)
    model.train(was_training)
    return total / max(count, 1)


@dataclass
class Progress:
    """Where a training run stands: what its checkpoint's ``train_state`` records besides the
    optimizer and the generator (``spent_s``: earlier calls' training time, when recorded)."""

    step: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    initial_val: float | None = None
    spent_s: float = 0.0


def make_optimizer(
    model: torch.nn.Module, tcfg: Any, no_decay: Callable[[str, Tensor], bool]
) -> torch.optim.AdamW:
    """AdamW (betas 0.9, 0.95) with ``tcfg.weight_decay`` on every parameter but the
    ``no_decay(name, parameter)`` ones."""
    named = list(model.named_parameters())
    decay = [p for n, p in named if not no_decay(n, p)]
    rest = [p for n, p in named if no_decay(n, p)]
    return torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": tcfg.weight_decay},
            {"params": rest, "weight_decay": 0.0},
        ],
        lr=tcfg.lr,
        betas=(0.9, 0.95),
    )


def resume_progress(
    state: Mapping[str, Any] | None, opt: torch.optim.Optimizer, gen: torch.Generator
) -> Progress:
    """The optimizer and generator state of a checkpoint's ``train_state`` loaded, and its
    progress; a fresh :class:`Progress` without one."""
    if state is None:
        return Progress()
    opt.load_state_dict(state["optimizer"])
    gen.set_state(state["generator"])
    return Progress(
        int(state["step"]),
        list(state.get("history", [])),
        state.get("initial_val_loss"),
        float(state.get("train_s", 0.0)),
    )


def train_state(
    progress: Progress, opt: torch.optim.Optimizer, gen: torch.Generator, tcfg: Any
) -> dict[str, Any]:
    """What a checkpoint keeps to resume the run."""
    return {
        "step": progress.step,
        "optimizer": opt.state_dict(),
        "generator": gen.get_state(),
        "history": progress.history,
        "train_config": asdict(tcfg),
        "initial_val_loss": progress.initial_val,
    }


@dataclass
class StepLoop:
    """The optimisation steps both trainers run (the embedded policy's and the state prior's);
    the hooks say what differs: how a batch is drawn (``draw(index, generator)``), its loss
    (``loss(batch, generator)``), the learning rate of a step, the validation loss (None: no
    validation data) every ``val_every`` steps and ``save`` every ``tcfg.save_every`` (and at
    the last step with ``save_last_step``)."""

    model: torch.nn.Module
    tcfg: Any
    opt: torch.optim.Optimizer
    gen: torch.Generator
    frames: int
    draw: Callable[[Tensor, torch.Generator], Any]
    loss: Callable[[Any, torch.Generator], Tensor]
    lr: Callable[[int], float]
    validate: Callable[[], float] | None
    val_every: int
    log_path: Path
    save: Callable[[], None]
    save_last_step: bool = False
    bar: Any = None

    def run(self, progress: Progress, t0: float) -> bool:
        """Step until ``tcfg.steps``; True when the time budget (``tcfg.max_minutes``, counted
        from ``t0``) stopped it first."""
        tcfg, running = self.tcfg, None
        while progress.step < tcfg.steps:
            if tcfg.max_minutes is not None and time.time() - t0 > 60.0 * tcfg.max_minutes:
                return True
            value, grad_norm = self.one_step(progress.step)
            progress.step += 1
            step = progress.step
            running = value if running is None else 0.98 * running + 0.02 * value
            if self.bar is not None:
                self.bar.update(1)
                self.bar.set_postfix(loss=f"{running:.4f}")
            if step % tcfg.log_every == 0 or step in (1, tcfg.steps):
                self.log(progress, running, grad_norm, t0)
            if step % tcfg.save_every == 0 or (self.save_last_step and step == tcfg.steps):
                self.save()
        return False

    def one_step(self, step: int) -> tuple[float, float]:
        """One optimizer step; returns the loss and the gradient norm before clipping."""
        idx = torch.randint(0, self.frames, (self.tcfg.batch_size,), generator=self.gen)
        batch = self.draw(idx, self.gen)
        for g in self.opt.param_groups:
            g["lr"] = self.lr(step)
        loss = self.loss(batch, self.gen)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.tcfg.grad_clip)
        self.opt.step()
        return float(loss.detach()), float(grad_norm)

    def log(self, progress: Progress, running: float, grad_norm: float, t0: float) -> None:
        """A line of ``train_log.jsonl`` (with the validation loss when it is due)."""
        step = progress.step
        rec: dict[str, Any] = {
            "step": step,
            "loss": running,
            "grad_norm": grad_norm,
            "lr": self.lr(step - 1),
            "elapsed_s": time.time() - t0,
        }
        if self.validate is not None and (step % self.val_every == 0 or step == self.tcfg.steps):
            rec["val_loss"] = self.validate()
            _log.info("step %d: train %.4f val %.4f", step, running, rec["val_loss"])
        progress.history.append(rec)
        with self.log_path.open("a") as f:
            f.write(json.dumps(rec) + "\n")


def _write_start(
    log_path: Path,
    run: Any,
    n_params: int,
    train_data: Any,
    val_data: Any,
    tcfg: TrainConfig,
    policy: Any,
) -> None:
    """The training log's first line: the run's data, sizes and configs."""
    start = {
        "event": "start",
        "params": n_params,
        "train_frames": len(train_data),
        "val_frames": len(val_data) if val_data else 0,
        "train_episodes": train_data.num_episodes,
        "tasks": train_data.tasks,
        "val_loss": run.initial_val,
        "train_config": asdict(tcfg),
        "policy_config": policy.config.to_dict(),
    }
    log_path.write_text(json.dumps(start) + "\n")


def train(
    episodes: Sequence[Episode],
    out_dir: str | Path,
    policy_config: EmbeddedPolicyConfig | None = None,
    train_config: TrainConfig | None = None,
    resume: bool = True,
    progress: bool = True,
    text_embed: Any = None,
) -> dict[str, Any]:
    """Train on ``episodes`` and write ``out_dir/last.pt`` (+ ``train_log.jsonl``, ``summary``).

    With ``resume`` and an existing ``last.pt`` the run continues from its step, optimizer and
    RNG state (the policy config and statistics come from the checkpoint). Returns a summary
    with initial/final training and validation losses.
    """
    from tqdm import tqdm

    tcfg = train_config or TrainConfig()
    torch.set_num_threads(tcfg.num_threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    policy, state = _start_policy(ckpt_path, resume, tcfg, policy_config)
    train_data, val_data = _datasets(policy, episodes, tcfg, text_embed, state is not None)
    model = policy.model.train().requires_grad_(True)
    opt = make_optimizer(model, tcfg, lambda n, p: p.ndim < 2 or "pos" in n)
    gen = torch.Generator().manual_seed(tcfg.seed)
    run = resume_progress(state, opt, gen)
    log_path = out / "train_log.jsonl"
    n_params = count_parameters(model)

    def validate() -> float:
        return evaluate_loss(model, val_data, beta=tcfg.time_beta)

    if run.step == 0:
        run.initial_val = validate() if val_data else None
        _write_start(log_path, run, n_params, train_data, val_data, tcfg, policy)

    def save() -> None:
        policy.save(ckpt_path, train_state(run, opt, gen, tcfg))

    bar = tqdm(total=tcfg.steps, initial=run.step, desc="policy train", disable=not progress)
    t0 = time.time()
    loop = StepLoop(
        model,
        tcfg,
        opt,
        gen,
        len(train_data),
        draw=lambda idx, g: train_data.batch(
            idx, tcfg.augment_shift, g, augment_prompts=tcfg.paraphrases
        ),
        loss=lambda batch, g: flow_matching_loss(model, batch, g, tcfg.time_beta),
        lr=lambda step: lr_at(step, tcfg),
        validate=validate if val_data else None,
        val_every=tcfg.save_every,
        log_path=log_path,
        save=save,
        save_last_step=True,
        bar=bar,
    )
    stopped_early = loop.run(run, t0)
    bar.close()
    if stopped_early or not ckpt_path.exists():
        save()
    summary = {
        "steps": run.step,
        "params": n_params,
        **_losses(model, train_data, val_data, run, tcfg),
        "checkpoint": str(ckpt_path),
        "stopped_early_by_time_budget": stopped_early,
        "wall_s": time.time() - t0,
        **({} if val_data is None else {"val_action_error": action_error(model, val_data)}),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    model.eval().requires_grad_(False)
    return summary


def _losses(
    model: EmbeddedFlowModel,
    train_data: ChunkDataset,
    val_data: ChunkDataset | None,
    run: Progress,
    tcfg: TrainConfig,
) -> dict[str, Any]:
    """The summary's data counts and losses at the start and the end of the run."""
    final_val = evaluate_loss(model, val_data, beta=tcfg.time_beta) if val_data else None
    final_train = evaluate_loss(model, train_data, beta=tcfg.time_beta)
    return {
        "train_frames": len(train_data),
        "val_frames": len(val_data) if val_data else 0,
        "tasks": train_data.tasks,
        "initial_val_loss": run.initial_val,
        "final_val_loss": final_val,
        "final_train_loss": final_train,
    }


def _start_policy(
    ckpt_path: Path, resume: bool, tcfg: TrainConfig, policy_config: EmbeddedPolicyConfig | None
) -> tuple[EmbeddedPolicy, dict[str, Any] | None]:
    """The policy to train and the ``train_state`` it resumes (None: a new run): the run's own
    checkpoint, ``tcfg.init_from``'s weights and statistics, or a seeded fresh network."""
    if resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path, expected_layout=None)
        return policy_from_checkpoint(ckpt), ckpt.get("train_state")
    if tcfg.init_from is not None:
        return policy_from_checkpoint(load_checkpoint(tcfg.init_from, expected_layout=None)), None
    torch.manual_seed(tcfg.seed)  # reproducible initialisation
    return EmbeddedPolicy(policy_config or EmbeddedPolicyConfig()), None


def _datasets(
    policy: EmbeddedPolicy,
    episodes: Sequence[Episode],
    tcfg: TrainConfig,
    text_embed: Any,
    resumed: bool,
) -> tuple[ChunkDataset, ChunkDataset | None]:
    """Training and validation chunks (statistics from the training split, unless the run
    resumes or fine-tunes: then the checkpoint's); the policy takes the processor and the
    data's description as metadata."""
    from assistron.sim.subtasks import get_subtask, subtask_names

    cfg, embed = policy.config, text_embed or policy.embed_prompts
    train_eps, val_eps = split_episodes(list(episodes), tcfg.val_fraction, tcfg.seed)
    train_phrases = {get_subtask(n).prompt: get_subtask(n).train_phrases for n in subtask_names()}
    keep_stats = resumed or tcfg.init_from is not None
    train_data = ChunkDataset(
        train_eps,
        cfg,
        embed,
        processor=policy.processor if keep_stats else None,
        paraphrases=train_phrases if tcfg.paraphrases else None,
    )
    policy.processor = train_data.processor
    policy.metadata.update(
        {
            "tasks": train_data.tasks,
            "train_episodes": train_data.num_episodes,
            "train_frames": len(train_data),
            "prompt_paraphrases": bool(tcfg.paraphrases),
        }
    )
    val_data = (
        ChunkDataset(val_eps, cfg, embed, processor=train_data.processor) if val_eps else None
    )
    return train_data, val_data


@torch.no_grad()
def action_error(
    model: EmbeddedFlowModel,
    data: ChunkDataset,
    num_steps: int = 10,
    executed_steps: int = 8,
    max_frames: int = 512,
    seed: int = 0,
) -> dict[str, float]:
    """Offline error of sampled chunks against the demonstrations, in robot units.

    Samples one chunk per frame (10 Euler steps from seeded noise) and compares its first
    ``executed_steps`` steps with the expert's: mean absolute joint-velocity error (rad/s), the
    same for a zero-velocity baseline, and the gripper command agreement (threshold 0.5).
    """
    from assistron.core.flow import sample

    model.eval()
    gen = torch.Generator().manual_seed(seed)
    frames = torch.arange(len(data))
    if len(data) > max_frames:
        frames = torch.linspace(0, len(data) - 1, max_frames).round().long()
    proc = data.processor
    errs, zero, grip = [], [], []
    for start in range(0, len(frames), 128):
        b = data.batch(frames[start : start + 128])
        feats = model.encode(b["images"], b["state"], b["text"])
        noise = torch.randn(b["actions"].shape, generator=gen)
        chunk = sample(lambda a, t, f=feats: model.velocity(f, a, t), noise, num_steps)
        pred = proc.unnormalize(chunk)[:, :executed_steps]
        true = proc.unnormalize(b["actions"])[:, :executed_steps]
        errs.append((pred[..., :7] - true[..., :7]).abs().mean(dim=(1, 2)))
        zero.append(true[..., :7].abs().mean(dim=(1, 2)))
        grip.append(((pred[..., 7] > 0.5) == (true[..., 7] > 0.5)).float().mean(dim=1))
    return {
        "joint_velocity_mae_rad_s": float(torch.cat(errs).mean()),
        "zero_action_mae_rad_s": float(torch.cat(zero).mean()),
        "gripper_agreement": float(torch.cat(grip).mean()),
        "frames": len(frames),
    }
