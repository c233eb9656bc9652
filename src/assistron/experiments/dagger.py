"""DAgger for the privileged-state prior (rung c', issue 22): states where users and the prior
take the arm, labelled by the scripted expert from each of them, and retraining.

One round:

1. **states** (:class:`~assistron.experiments.start_states.StartState`): where simulated users
   leave the arm (captured scene-recovery episodes on *training* scenes, never the evaluation
   scenes) and where the current prior drives itself from there (:func:`prior_states`);
2. **labels** (:func:`label_states`): from each state the scripted expert, resuming from
   where things are (:func:`assistron.sim.resume.resume`), runs the sub-task on for up to
   ``max_steps``; a successful run becomes a demonstration (state, object poses, clean action),
   exactly like the base demonstrations (DART noise on the executed action);
3. **retrain** (:func:`finetune`): the previous round's prior trained further on the base
   demonstrations plus every round's labels (the DAgger aggregate);
4. **score** it alone from the frozen start states of the calibration population
   (:func:`assistron.experiments.start_states.score_prior`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistron.experiments.start_states import (
    PlanController,
    StartState,
    integration_state,
    restore,
    scoring_env,
)

_log = logging.getLogger(__name__)

TRAINING_SCENES = range(5000, 6000)
"""Scene seeds the DAgger collection may use (no evaluation, calibration or held-out seed)."""


def check_training_states(states: Sequence[StartState]) -> None:
    """Refuse states from scenes outside :data:`TRAINING_SCENES` (ValueError names them)."""
    bad = sorted({s.scene_seed for s in states if s.scene_seed not in TRAINING_SCENES})
    if bad:
        raise ValueError(
            f"states from scene seeds {bad[:5]} are not training scenes (5000-5999): DAgger "
            "must not see the evaluation, calibration or held-out scenes"
        )


def prior_states(
    policy: Any,
    starts: Sequence[StartState],
    time_s: float = 10.0,
    every_s: float = 1.0,
    seed: int = 0,
    progress: bool = True,
) -> list[StartState]:
    """Where ``policy`` alone drives from each of ``starts`` (the sub-task's canonical prompt,
    the gripper its own): a state every ``every_s`` seconds for ``time_s`` seconds, until the
    sub-task holds or the episode ends."""
    from tqdm import tqdm

    from assistron.policies.evaluate import with_images
    from assistron.sim.resume import held_object
    from assistron.sim.subtasks import get_subtask

    check_training_states(starts)
    env = scoring_env()
    controller = PlanController(policy, seed=seed)
    privileged = bool(getattr(policy, "privileged", False))
    every, out = max(1, round(every_s * 15)), []
    try:
        for i, st in enumerate(tqdm(starts, desc="prior rollouts", disable=not progress)):
            obs = restore(env, st)
            controller.reset(seed=seed * 100_003 + i)
            prompt = get_subtask(st.subtask).prompt
            for k in range(1, round(time_s * 15) + 1):
                if controller.needs_observation and not privileged:
                    obs = with_images(env, obs)
                obs, _, term, trunc, info = env.step(controller.act(obs, prompt))
                if term or trunc or info["success"].get(st.subtask):
                    break
                if k % every == 0:
                    held = held_object(env)
                    out.append(
                        StartState(
                            f"{st.key}__prior{k:04d}",
                            st.key,
                            "prior",
                            st.user,
                            st.scene_seed,
                            st.t + k / 15,
                            st.into_s + k / 15,
                            st.subtask,
                            "prior",
                            held is not None and held in get_subtask(st.subtask).object,
                            tuple(n for n, v in info["success"].items() if v),
                            float(env.data.ctrl[7]),
                            integration_state(env),
                        )
                    )
    finally:
        env.close()
    return out


def label_states(
    states: Sequence[StartState],
    max_steps: int = 225,
    dart_noise: float = 0.05,
    seed: int = 0,
    progress: bool = True,
    workers: int = 1,
) -> tuple[list[Any], dict[str, int]]:
    """The scripted expert from each state (see the module docstring): the demonstrations of
    the runs that achieved their sub-task, and counts (``saved``, ``failed``, ``short``).

    ``workers`` > 1 labels contiguous slices in that many processes; the result is the serial
    one (each state's DART noise is drawn from ``(seed, its index)``), in the same order."""
    check_training_states(states)
    if workers <= 1 or len(states) < 2 * workers:
        return _label_slice(list(states), 0, max_steps, dart_noise, seed, progress)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    bounds = np.linspace(0, len(states), workers + 1).astype(int)
    slices = [(list(states[a:b]), int(a)) for a, b in zip(bounds[:-1], bounds[1:])]
    episodes: list[Any] = []
    counts = {"saved": 0, "failed": 0, "short": 0}
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [
            pool.submit(_label_slice, part, start, max_steps, dart_noise, seed, False)
            for part, start in slices
        ]
        for fut in tqdm(futures, desc=f"expert labels ({workers} workers)", disable=not progress):
            eps, c = fut.result()
            episodes.extend(eps)
            for k, v in c.items():
                counts[k] += v
    return episodes, counts


def _label_slice(
    states: list[StartState],
    start: int,
    max_steps: int,
    dart_noise: float,
    seed: int,
    progress: bool,
) -> tuple[list[Any], dict[str, int]]:
    """:func:`label_states` on ``states``, the first being state number ``start`` of the run."""
    from tqdm import tqdm

    from assistron.policies.state.demos import StateEpisode
    from assistron.sim.resume import resume
    from assistron.sim.subtasks import get_subtask

    env = scoring_env()
    episodes: list[StateEpisode] = []
    counts = {"saved": 0, "failed": 0, "short": 0}
    try:
        for j, st in enumerate(tqdm(states, desc="expert labels", disable=not progress)):
            obs = restore(env, st)
            rng = np.random.default_rng([seed, start + j])
            rows: tuple[list, list, list] = ([], [], [])
            info: dict[str, Any] = {"success": {}}
            for k, step in enumerate(resume(env, st.subtask)):
                if k >= max_steps:
                    break
                rows[0].append(np.concatenate([obs["joint_position"], obs["gripper_position"]]))
                rows[1].append(obs["object_poses"])
                rows[2].append(np.asarray(step.action, np.float32))
                executed = step.action.copy()
                if dart_noise > 0:
                    executed[:7] += rng.normal(0.0, dart_noise, 7).astype(np.float32)
                obs, _, term, trunc, info = env.step(executed)
                if term or trunc:
                    break
            if len(rows[2]) < 15:
                counts["short"] += 1
                continue
            if not info["success"].get(st.subtask, False):
                counts["failed"] += 1
                continue
            counts["saved"] += 1
            episodes.append(
                StateEpisode(
                    np.asarray(rows[0], np.float32),
                    np.asarray(rows[1], np.float32),
                    np.asarray(rows[2], np.float32),
                    get_subtask(st.subtask).prompt,
                    st.subtask,
                    int(st.scene_seed),
                    "dagger",
                    float(dart_noise),
                )
            )
    finally:
        env.close()
    return episodes, counts


def write_labels(root: str | Path, episodes: Sequence[Any]) -> list[Path]:
    """Write label episodes as state-demo files (one per scene seed) under ``root``."""
    from assistron.policies.state.demos import seed_file, write_seed_file

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    by_seed: dict[int, list[Any]] = {}
    for e in episodes:
        by_seed.setdefault(int(e.seed), []).append(e)
    paths = []
    for s, eps in sorted(by_seed.items()):
        attempts = [(e.subtask, "saved") for e in eps]
        paths.append(write_seed_file(seed_file(root, s), eps, attempts))
    return paths


def finetune(
    init: str | Path,
    episodes: Sequence[Any],
    out_dir: str | Path,
    steps: int = 4000,
    lr: float = 3e-4,
    batch_size: int = 256,
    max_minutes: float | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Train the state prior at ``init`` further on ``episodes`` (its normalization kept), with
    warmup and cosine decay from ``lr`` over ``steps``; resumable in ``out_dir``."""
    import torch

    from assistron.policies.state.policy import load_state_checkpoint, policy_from_checkpoint
    from assistron.policies.state.train import StateTrainConfig, train_state_prior

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tcfg = StateTrainConfig(
        steps=steps,
        lr=lr,
        batch_size=batch_size,
        warmup_steps=100,
        max_minutes=max_minutes,
        seed=seed,
        val_every=500,
        save_every=500,
    )
    if not (out / "last.pt").exists():
        ckpt = load_state_checkpoint(init, expected_layout=None)
        policy = policy_from_checkpoint(ckpt, source=str(init))
        model = policy.model
        decay = [p for p in model.parameters() if p.ndim >= 2]
        no_decay = [p for p in model.parameters() if p.ndim < 2]
        opt = torch.optim.AdamW(
            [
                {"params": decay, "weight_decay": tcfg.weight_decay},
                {"params": no_decay, "weight_decay": 0.0},
            ],
            lr=lr,
            betas=(0.9, 0.95),
        )
        policy.metadata["init_from"] = str(init)
        policy.save(
            out / "last.pt",
            {
                "step": 0,
                "optimizer": opt.state_dict(),
                "generator": torch.Generator().manual_seed(seed).get_state(),
                "history": [],
                "train_config": {},
                "initial_val_loss": None,
                "train_s": 0.0,
            },
        )
    return train_state_prior(episodes, out, train_config=tcfg, resume=True)
