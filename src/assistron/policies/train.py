"""Flow-matching training of the embedded policy (CPU-friendly, resumable).

Loss (paper Appendix "Preliminary: Flow Matching", CFM objective): sample ``t`` as pi0 does,
``a_t = t a1 + (1-t) eps``, target ``v = a1 - eps``, mean squared error over the whole
(H, 32) chunk. pi0 draws its noise level from Beta(1.5, 1) in openpi's time ``s`` (1 = noise),
emphasising noisy times; in the paper convention that is ``t = 1 - (0.001 + 0.999 s)``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from assistron.flow import conditional_path
from assistron.policies.data import ChunkDataset, Episode, split_episodes
from assistron.policies.embedded.config import EmbeddedPolicyConfig
from assistron.policies.embedded.model import EmbeddedFlowModel, count_parameters
from assistron.policies.embedded.policy import EmbeddedPolicy, load_checkpoint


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
    state: dict[str, Any] | None = None
    if resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path, expected_layout=None)
        from assistron.policies.embedded.policy import policy_from_checkpoint

        policy = policy_from_checkpoint(ckpt)
        state = ckpt.get("train_state")
    elif tcfg.init_from is not None:
        from assistron.policies.embedded.policy import policy_from_checkpoint

        policy = policy_from_checkpoint(load_checkpoint(tcfg.init_from, expected_layout=None))
    else:
        torch.manual_seed(tcfg.seed)  # reproducible initialisation
        policy = EmbeddedPolicy(policy_config or EmbeddedPolicyConfig())
    cfg = policy.config
    embed = text_embed or policy.embed_prompts

    train_eps, val_eps = split_episodes(list(episodes), tcfg.val_fraction, tcfg.seed)
    from assistron.sim.subtasks import get_subtask, subtask_names

    train_phrases = {get_subtask(n).prompt: get_subtask(n).train_phrases for n in subtask_names()}

    keep_stats = state is not None or tcfg.init_from is not None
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

    model = policy.model.train().requires_grad_(True)
    decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "pos" not in n]
    no_decay = [p for n, p in model.named_parameters() if p.ndim < 2 or "pos" in n]
    opt = torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": tcfg.weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=tcfg.lr,
        betas=(0.9, 0.95),
    )
    gen = torch.Generator().manual_seed(tcfg.seed)
    step = 0
    history: list[dict[str, float]] = []
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        gen.set_state(state["generator"])
        step = int(state["step"])
        history = list(state.get("history", []))
    log_path = out / "train_log.jsonl"
    n_params = count_parameters(model)
    initial_val = state.get("initial_val_loss") if state is not None else None
    if step == 0:
        initial_val = evaluate_loss(model, val_data, beta=tcfg.time_beta) if val_data else None
        with log_path.open("w") as f:
            f.write(
                json.dumps(
                    {
                        "event": "start",
                        "params": n_params,
                        "train_frames": len(train_data),
                        "val_frames": len(val_data) if val_data else 0,
                        "train_episodes": train_data.num_episodes,
                        "tasks": train_data.tasks,
                        "val_loss": initial_val,
                        "train_config": asdict(tcfg),
                        "policy_config": cfg.to_dict(),
                    }
                )
                + "\n"
            )

    def save() -> None:
        policy.save(
            ckpt_path,
            {
                "step": step,
                "optimizer": opt.state_dict(),
                "generator": gen.get_state(),
                "history": history,
                "train_config": asdict(tcfg),
                "initial_val_loss": initial_val,
            },
        )

    bar = tqdm(
        total=tcfg.steps,
        initial=step,
        desc="policy train",
        disable=not progress,
        dynamic_ncols=True,
    )
    running, t0 = None, time.time()
    stopped_early = False
    while step < tcfg.steps:
        if tcfg.max_minutes is not None and time.time() - t0 > 60.0 * tcfg.max_minutes:
            stopped_early = True
            save()
            break
        idx = torch.randint(0, len(train_data), (tcfg.batch_size,), generator=gen)
        batch = train_data.batch(idx, tcfg.augment_shift, gen, augment_prompts=tcfg.paraphrases)
        for g in opt.param_groups:
            g["lr"] = lr_at(step, tcfg)
        loss = flow_matching_loss(model, batch, gen, tcfg.time_beta)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
        opt.step()
        step += 1
        value = float(loss.detach())
        running = value if running is None else 0.98 * running + 0.02 * value
        bar.update(1)
        bar.set_postfix(loss=f"{running:.4f}")
        if step % tcfg.log_every == 0 or step == tcfg.steps or step == 1:
            rec: dict[str, Any] = {
                "step": step,
                "loss": running,
                "grad_norm": float(grad_norm),
                "lr": lr_at(step - 1, tcfg),
                "elapsed_s": time.time() - t0,
            }
            if val_data is not None and (step % tcfg.save_every == 0 or step == tcfg.steps):
                rec["val_loss"] = evaluate_loss(model, val_data, beta=tcfg.time_beta)
            history.append(rec)
            with log_path.open("a") as f:
                f.write(json.dumps(rec) + "\n")
        if step % tcfg.save_every == 0 or step == tcfg.steps:
            save()
    bar.close()
    if not ckpt_path.exists():
        save()
    final_val = evaluate_loss(model, val_data, beta=tcfg.time_beta) if val_data else None
    final_train = evaluate_loss(model, train_data, beta=tcfg.time_beta)
    summary = {
        "steps": step,
        "params": n_params,
        "train_frames": len(train_data),
        "val_frames": len(val_data) if val_data else 0,
        "tasks": train_data.tasks,
        "initial_val_loss": initial_val,
        "final_val_loss": final_val,
        "final_train_loss": final_train,
        "checkpoint": str(ckpt_path),
        "stopped_early_by_time_budget": stopped_early,
        "wall_s": time.time() - t0,
    }
    if val_data is not None:
        summary["val_action_error"] = action_error(model, val_data)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    model.eval().requires_grad_(False)
    return summary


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
    from assistron.flow import sample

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
