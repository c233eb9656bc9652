"""Flow-matching training of the privileged-state prior (CPU, one thread, resumable).

Same objective and time convention as the embedded policy
(:mod:`assistron.policies.training.train`): ``a_t = t a1 + (1 - t) eps``
(:func:`assistron.core.flow.conditional_path`), target ``v = a1 - eps``, ``t`` from pi0's
Beta(1.5, 1) noise-level distribution; the loss is the mean squared error over the executed part
of the (H, 8) chunk (the padded dims have their exact velocity, nothing to learn). Chunks past an
episode's end hold still with the last gripper command
(:func:`assistron.policies.training.data.action_chunks`). Prompts are augmented with each
sub-task's training paraphrases, as the shipped embedded policy was.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.core.flow import conditional_path, sample
from assistron.errors import DataError
from assistron.policies.state.config import StatePriorConfig
from assistron.policies.state.features import raw_features
from assistron.policies.state.model import StateFlowModel, count_parameters
from assistron.policies.state.policy import (
    StatePriorPolicy,
    StatePriorProcessor,
    load_state_checkpoint,
    policy_from_checkpoint,
)
from assistron.policies.training.data import action_chunks
from assistron.policies.training.state.demos import StateEpisode
from assistron.policies.training.train import (
    Progress,
    StepLoop,
    make_optimizer,
    resume_progress,
    sample_time,
    train_state,
)

_log = logging.getLogger(__name__)


@dataclass
class StateTrainConfig:
    """Optimisation settings (AdamW, linear warmup then cosine decay)."""

    steps: int = 12_000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 300
    min_lr_ratio: float = 0.05
    grad_clip: float = 1.0
    time_beta: tuple[float, float] = (1.5, 1.0)
    val_fraction: float = 0.1  # share of recorded seeds (scenes) held out for validation
    log_every: int = 100
    val_every: int = 1000
    save_every: int = 1000
    seed: int = 0
    num_threads: int = 1
    max_minutes: float | None = None  # wall-clock budget: save and stop when spent
    paraphrases: bool = True  # half of each batch prompted with a SubTask.train_phrases wording


class StateChunkDataset:
    """Every frame with its normalized features, its (H, 8) action chunk and its prompt."""

    def __init__(
        self,
        episodes: Sequence[StateEpisode],
        config: StatePriorConfig,
        text_embed: Callable[[list[str]], Tensor],
        processor: StatePriorProcessor | None = None,
        paraphrases: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        if not episodes:
            raise DataError("no episodes to train on: record state demonstrations first")
        horizon = config.layout.horizon
        raw = np.concatenate(
            [raw_features(e.state[:, :7], e.state[:, 7:], e.object_poses)[0] for e in episodes]
        )
        chunks = np.concatenate([action_chunks(e.action, horizon) for e in episodes])
        if processor is None:
            actions = np.concatenate([e.action for e in episodes])
            processor = StatePriorProcessor.from_data(config, actions, raw)
        self.processor = processor
        self.features = processor.normalize_features(raw)
        self.actions = processor.normalize(torch.from_numpy(chunks))
        self.tasks = sorted({e.prompt for e in episodes})
        self.task_embeddings = torch.as_tensor(text_embed(self.tasks)).float()
        index = {t: i for i, t in enumerate(self.tasks)}
        self.task_ids = torch.cat(
            [torch.full((len(e),), index[e.prompt], dtype=torch.long) for e in episodes]
        )
        variants = [list(paraphrases.get(t, ())) if paraphrases else [] for t in self.tasks]
        self.variant_embeddings = [
            torch.as_tensor(text_embed(v)).float() if v else None for v in variants
        ]
        self.num_episodes = len(episodes)
        self.action_dim = config.layout.action_dim

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def batch(
        self,
        index: Tensor,
        generator: torch.Generator | None = None,
        augment_prompts: bool = False,
    ) -> dict[str, Tensor]:
        """``features`` (B, F), ``text`` (B, 384), ``actions`` (B, H, D) zero-padded."""
        ids = self.task_ids[index]
        text = self.task_embeddings[ids]
        if augment_prompts and any(v is not None for v in self.variant_embeddings):
            text = text.clone()
            pick = torch.rand(len(index), generator=generator) < 0.5
            for i in torch.nonzero(pick).flatten().tolist():
                var = self.variant_embeddings[int(ids[i])]
                if var is not None:
                    text[i] = var[int(torch.randint(0, len(var), (1,), generator=generator))]
        a = self.actions[index]
        pad = a.new_zeros((*a.shape[:-1], self.action_dim - a.shape[-1]))
        return {"features": self.features[index], "text": text, "actions": torch.cat([a, pad], -1)}


def state_flow_loss(
    model: StateFlowModel,
    batch: Mapping[str, Tensor],
    generator: torch.Generator | None = None,
    beta: Sequence[float] = (1.5, 1.0),
) -> Tensor:
    """``E ||v(a_t, t) - (a1 - eps)||^2`` over the executed dims of the chunk."""
    a1 = batch["actions"]
    e = model.cfg.layout.executed_dims
    eps = torch.randn(a1.shape, generator=generator)
    t = sample_time(a1.shape[0], beta, generator)
    a_t, target = conditional_path(a1, eps, t[:, None, None])
    v = model.velocity(model.encode(batch["features"], batch["text"]), a_t, t)
    return torch.mean((v[..., :e] - target[..., :e]) ** 2)


def lr_at(step: int, cfg: StateTrainConfig) -> float:
    """Linear warmup then cosine decay to ``min_lr_ratio * lr``."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
    return cfg.lr * (
        cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))
    )


@torch.no_grad()
def evaluate_loss(
    model: StateFlowModel,
    data: StateChunkDataset,
    beta: Sequence[float] = (1.5, 1.0),
    max_frames: int = 4096,
    seed: int = 1234,
) -> float:
    """Loss on at most ``max_frames`` evenly spaced frames with fixed noise (comparable)."""
    was = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    frames = torch.linspace(0, len(data) - 1, min(len(data), max_frames)).round().long()
    total = 0.0
    for start in range(0, len(frames), 1024):
        idx = frames[start : start + 1024]
        total += float(state_flow_loss(model, data.batch(idx), gen, beta)) * len(idx)
    model.train(was)
    return total / len(frames)


@torch.no_grad()
def action_error(
    model: StateFlowModel,
    data: StateChunkDataset,
    num_steps: int = 10,
    executed_steps: int = 8,
    max_frames: int = 1024,
    seed: int = 0,
) -> dict[str, float]:
    """Offline error of sampled chunks against the expert's, in robot units: joint-velocity
    MAE over the first ``executed_steps`` steps (and a zero-velocity baseline's), gripper
    agreement at 0.5 (as :func:`assistron.policies.training.train.action_error` reports)."""
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    frames = torch.linspace(0, len(data) - 1, min(len(data), max_frames)).round().long()
    proc = data.processor
    b = data.batch(frames)
    enc = model.encode(b["features"], b["text"])
    noise = torch.randn(b["actions"].shape, generator=gen)
    chunk = sample(lambda a, t: model.velocity(enc, a, t), noise, num_steps)
    pred = proc.unnormalize(chunk)[:, :executed_steps]
    true = proc.unnormalize(b["actions"])[:, :executed_steps]
    return {
        "joint_velocity_mae_rad_s": float((pred[..., :7] - true[..., :7]).abs().mean()),
        "zero_action_mae_rad_s": float(true[..., :7].abs().mean()),
        "gripper_agreement": float(((pred[..., 7] > 0.5) == (true[..., 7] > 0.5)).float().mean()),
        "padded_dims_max_abs": float(chunk[..., proc.layout.executed_dims :].abs().max()),
        "frames": len(frames),
    }


def split_by_seed(
    episodes: Sequence[StateEpisode], val_fraction: float, seed: int = 0
) -> tuple[list[StateEpisode], list[StateEpisode]]:
    """Hold out whole scenes: every episode of a validation seed goes to validation."""
    seeds = sorted({e.seed for e in episodes})
    n_val = min(len(seeds) - 1, math.floor(len(seeds) * val_fraction)) if len(seeds) > 1 else 0
    order = np.random.default_rng(seed).permutation(len(seeds))
    val = {seeds[i] for i in order[:n_val]}
    return [e for e in episodes if e.seed not in val], [e for e in episodes if e.seed in val]


def _start_policy(
    ckpt_path: Path,
    resume: bool,
    tcfg: StateTrainConfig,
    policy_config: StatePriorConfig | None,
    text_encoder: Any,
) -> tuple[StatePriorPolicy, dict[str, Any] | None]:
    """The policy to train and its saved training state: resumed from ``ckpt_path`` if asked
    and present, else a fresh one from ``policy_config`` (seeded)."""
    if resume and ckpt_path.exists():
        ckpt = load_state_checkpoint(ckpt_path, expected_layout=None)
        return policy_from_checkpoint(ckpt, text_encoder, str(ckpt_path)), ckpt.get("train_state")
    torch.manual_seed(tcfg.seed)
    return StatePriorPolicy(policy_config or StatePriorConfig(), text_encoder=text_encoder), None


def _write_start(
    log_path: Path,
    run: Progress,
    n_params: int,
    train_data: StateChunkDataset,
    val_data: StateChunkDataset | None,
    val_episodes: int,
    data_s: float,
    tcfg: StateTrainConfig,
    policy: StatePriorPolicy,
) -> None:
    """The training log's first line (the run's data, sizes and configs), also logged."""
    n_val = len(val_data) if val_data else 0
    start = {
        "event": "start",
        "params": n_params,
        "train_frames": len(train_data),
        "val_frames": n_val,
        "train_episodes": train_data.num_episodes,
        "val_episodes": val_episodes,
        "val_loss": run.initial_val,
        "data_prep_s": data_s,
        "train_config": asdict(tcfg),
        "policy_config": policy.config.to_dict(),
    }
    log_path.write_text(json.dumps(start) + "\n")
    _log.info(
        "state prior: %d params, %d train / %d val frames, initial val loss %s",
        *(n_params, len(train_data), n_val, run.initial_val),
    )


def train_state_prior(
    episodes: Sequence[StateEpisode],
    out_dir: str | Path,
    policy_config: StatePriorConfig | None = None,
    train_config: StateTrainConfig | None = None,
    resume: bool = True,
    text_encoder: Any = None,
) -> dict[str, Any]:
    """Train on ``episodes``; writes ``out_dir/last.pt`` (with the optimizer, resumable),
    ``train_log.jsonl`` and ``summary.json``. Returns the summary (losses, counts, wall time)."""
    tcfg = train_config or StateTrainConfig()
    torch.set_num_threads(tcfg.num_threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    policy, state = _start_policy(ckpt_path, resume, tcfg, policy_config, text_encoder)
    train_eps, val_eps = split_by_seed(list(episodes), tcfg.val_fraction, tcfg.seed)
    t_data = time.time()
    train_data, val_data = _datasets(policy, train_eps, val_eps, tcfg, state is not None)
    data_s = time.time() - t_data
    model = policy.model.train().requires_grad_(True)
    opt = make_optimizer(model, tcfg, lambda n, p: p.ndim < 2)
    gen = torch.Generator().manual_seed(tcfg.seed)
    run = resume_progress(state, opt, gen)
    log_path = out / "train_log.jsonl"
    n_params = count_parameters(model)

    def validate() -> float:
        return evaluate_loss(model, val_data, tcfg.time_beta)

    if run.step == 0:
        run.initial_val = validate() if val_data else None
        _write_start(
            log_path, run, n_params, train_data, val_data, len(val_eps), data_s, tcfg, policy
        )
    t0 = time.time() - run.spent_s

    def save() -> None:
        policy.save(ckpt_path, {**train_state(run, opt, gen, tcfg), "train_s": time.time() - t0})

    loop = StepLoop(
        model,
        tcfg,
        opt,
        gen,
        len(train_data),
        draw=lambda idx, g: train_data.batch(idx, g, augment_prompts=tcfg.paraphrases),
        loss=lambda batch, g: state_flow_loss(model, batch, g, tcfg.time_beta),
        lr=lambda step: lr_at(step, tcfg),
        validate=validate if val_data else None,
        val_every=tcfg.val_every,
        log_path=log_path,
        save=save,
    )
    stopped_early = loop.run(run, t0)
    save()
    train_s = time.time() - t0
    summary = {
        "steps": run.step,
        "params": n_params,
        **_losses(model, train_data, val_data, len(val_eps), run, tcfg),
        "stopped_early_by_time_budget": stopped_early,
        "train_s": train_s,
        "data_prep_s": data_s,
        "checkpoint": str(ckpt_path),
    }
    if val_data is not None:
        summary["val_action_error"] = action_error(model, val_data)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    model.eval().requires_grad_(False)
    return summary


def _losses(
    model: StateFlowModel,
    train_data: StateChunkDataset,
    val_data: StateChunkDataset | None,
    val_episodes: int,
    run: Progress,
    tcfg: StateTrainConfig,
) -> dict[str, Any]:
    """The summary's data counts and losses at the start and the end of the run."""
    final_val = evaluate_loss(model, val_data, tcfg.time_beta) if val_data else None
    return {
        "train_frames": len(train_data),
        "val_frames": len(val_data) if val_data else 0,
        "train_episodes": train_data.num_episodes,
        "val_episodes": val_episodes,
        "tasks": train_data.tasks,
        "initial_val_loss": run.initial_val,
        "final_val_loss": final_val,
        "final_train_loss": evaluate_loss(model, train_data, tcfg.time_beta),
    }


def _datasets(
    policy: StatePriorPolicy,
    train_eps: list[StateEpisode],
    val_eps: list[StateEpisode],
    tcfg: StateTrainConfig,
    resumed: bool,
) -> tuple[StateChunkDataset, StateChunkDataset | None]:
    """Training and validation chunks (statistics from the training seeds unless the run
    resumes); the policy takes the processor and the data's description as metadata."""
    from assistron.sim.subtasks import get_subtask, subtask_names

    cfg = policy.config
    phrases = {get_subtask(n).prompt: get_subtask(n).train_phrases for n in subtask_names()}
    train_data = StateChunkDataset(
        train_eps,
        cfg,
        policy.embed_prompts,
        processor=policy.processor if resumed else None,
        paraphrases=phrases if tcfg.paraphrases else None,
    )
    policy.processor = train_data.processor
    val_data = (
        StateChunkDataset(val_eps, cfg, policy.embed_prompts, processor=train_data.processor)
        if val_eps
        else None
    )
    policy.metadata.update(
        {
            "privileged": "object poses + proprioception; an upper bound on the prior, not a VLA",
            "tasks": train_data.tasks,
            "train_episodes": train_data.num_episodes,
            "train_frames": len(train_data),
            "train_seeds": sorted({e.seed for e in train_eps}),
            "val_seeds": sorted({e.seed for e in val_eps}),
            "prompt_paraphrases": bool(tcfg.paraphrases),
        }
    )
    return train_data, val_data


def export_checkpoint(run_checkpoint: str | Path, out: str | Path) -> Path:
    """The inference checkpoint (no optimizer state) of a training run's ``last.pt``."""
    ckpt = load_state_checkpoint(run_checkpoint, expected_layout=None)
    policy = policy_from_checkpoint(ckpt, source=str(run_checkpoint))
    state = ckpt.get("train_state") or {}
    policy.metadata["train_steps"] = int(state.get("step", 0))
    return policy.save(out)
