"""DAgger for the privileged-state prior (rung c'): states where users and the prior take the
arm, labelled by the scripted expert from each of them, and retraining.

One round: 1. **states** (:class:`~assistron.experiments.start_states.StartState`): where
simulated users leave the arm (captured on *training* scenes, never the evaluation scenes) and
where the current prior drives itself from there (:func:`prior_states`); 2. **labels**
(:func:`label_states`): from each state the scripted expert, resuming from where things are
(:func:`assistron.sim.resume.resume`), runs the sub-task on for up to ``max_steps``; a success
becomes a demonstration like the base ones (DART noise on the executed action); 3. **retrain**
(:func:`finetune`) the previous round's prior on the base demonstrations plus every round's labels
(the DAgger aggregate); 4. **score** it alone from the frozen start states of the calibration
population (:func:`assistron.experiments.start_states.score_prior`).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistron.errors import DataError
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
        raise DataError(
            f"states from scene seeds {bad[:5]} are not training scenes (5000-5999): DAgger "
            "must not see the evaluation, calibration or held-out scenes; capture its start "
            "states from training scenes"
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

    from assistron.policies.training.evaluate import with_images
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
    parts = _in_slices(_label_slice, states, workers, progress, max_steps, dart_noise, seed)
    return [e for eps, _ in parts for e in eps], _total([c for _, c in parts])


def label_states_vision(
    states: Sequence[StartState],
    root: str | Path,
    max_steps: int = 225,
    dart_noise: float = 0.05,
    seed: int = 0,
    progress: bool = True,
    workers: int = 1,
) -> tuple[list[Path], dict[str, int]]:
    """:func:`label_states` for the vision stand-in: each saved run is an episode of the
    embedded policy's recording layout (both cameras at 224 px, the joints, the clean action;
    as ``assistron policy record`` writes them), under ``root/part-K`` (one per worker).
    Returns the recording roots and the counts."""
    check_training_states(states)
    root = Path(root)
    parts = _in_slices(
        _label_slice_vision, states, workers, progress, max_steps, dart_noise, seed, root
    )
    return [r for r, _ in parts if r is not None], _total([c for _, c in parts])


def _in_slices(fn: Any, states: Sequence[StartState], workers: int, progress: bool, *args: Any):
    """``fn(slice, first_index, *args, progress)`` over ``workers`` contiguous slices of
    ``states`` (in spawned processes when more than one), results in order."""
    if workers <= 1 or len(states) < 2 * workers:
        return [fn(list(states), 0, *args, progress)]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    bounds = np.linspace(0, len(states), workers + 1).astype(int)
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [
            pool.submit(fn, list(states[a:b]), int(a), *args, False)
            for a, b in itertools.pairwise(bounds)
        ]
        desc = f"expert labels ({workers} workers)"
        return [f.result() for f in tqdm(futures, desc=desc, disable=not progress)]


def _total(counts: Sequence[dict[str, int]]) -> dict[str, int]:
    out = {"saved": 0, "failed": 0, "short": 0}
    for c in counts:
        for k, v in c.items():
            out[k] += v
    return out


def expert_from(
    env: Any,
    obs: dict[str, Any],
    subtask: str,
    record: Any,
    max_steps: int,
    dart_noise: float,
    rng: np.random.Generator,
) -> str:
    """The scripted expert resumed in ``env`` (observation ``obs``) on ``subtask`` for at most
    ``max_steps``: ``record(obs, clean_action)`` each step while the executed action carries
    DART noise. Returns ``saved`` (the sub-task holds), ``failed`` or ``short`` (< 1 s)."""
    from assistron.sim.resume import resume

    info: dict[str, Any] = {"success": {}}
    n = 0
    for n, step in enumerate(resume(env, subtask), start=1):
        if n > max_steps:
            n -= 1
            break
        record(obs, np.asarray(step.action, np.float32))
        executed = step.action.copy()
        if dart_noise > 0:
            executed[:7] += rng.normal(0.0, dart_noise, 7).astype(np.float32)
        obs, _, term, trunc, info = env.step(executed)
        if term or trunc:
            break
    if n < 15:
        return "short"
    return "saved" if info["success"].get(subtask, False) else "failed"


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

    from assistron.policies.training.state.demos import StateEpisode
    from assistron.sim.subtasks import get_subtask

    env = scoring_env()
    episodes: list[StateEpisode] = []
    counts = {"saved": 0, "failed": 0, "short": 0}
    try:
        for j, st in enumerate(tqdm(states, desc="expert labels", disable=not progress)):
            obs = restore(env, st)
            rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

            def keep(o: dict[str, Any], a: np.ndarray, rows: list = rows) -> None:
                q = np.concatenate([o["joint_position"], o["gripper_position"]])
                rows.append((q, o["object_poses"], a))

            rng = np.random.default_rng([seed, start + j])
            outcome = expert_from(env, obs, st.subtask, keep, max_steps, dart_noise, rng)
            counts[outcome] += 1
            if outcome != "saved":
                continue
            q, poses, act = (np.asarray(c, np.float32) for c in zip(*rows, strict=True))
            prompt = get_subtask(st.subtask).prompt
            episodes.append(
                StateEpisode(
                    q, poses, act, prompt, st.subtask, int(st.scene_seed), "dagger", dart_noise
                )
            )
    finally:
        env.close()
    return episodes, counts


def _label_slice_vision(
    states: list[StartState],
    start: int,
    max_steps: int,
    dart_noise: float,
    seed: int,
    root: Path,
    progress: bool,
) -> tuple[Path | None, dict[str, int]]:
    """:func:`label_states_vision` on ``states`` into ``root/part-<start>``."""
    from tqdm import tqdm

    from assistron.policies.training.demos import demo_frame
    from assistron.recording import EpisodeWriter, default_features
    from assistron.sim.subtasks import get_subtask

    env = scoring_env(render=True)
    counts = {"saved": 0, "failed": 0, "short": 0}
    out = root / f"part-{start:06d}"
    size = env.config.image_size
    try:
        with EpisodeWriter(out, fps=15, features=default_features((size, size, 3))) as writer:
            for j, st in enumerate(tqdm(states, desc="expert labels", disable=not progress)):
                obs = restore(env, st)
                rng = np.random.default_rng([seed, start + j])

                def keep(o: dict[str, Any], a: np.ndarray) -> None:
                    writer.add_frame(demo_frame(o, a))

                outcome = expert_from(env, obs, st.subtask, keep, max_steps, dart_noise, rng)
                counts[outcome] += 1
                if outcome == "saved":
                    extras = {"seed": int(st.scene_seed), "subtask": st.subtask}
                    extras |= {"scenes": "dagger", "dart_noise": float(dart_noise)}
                    writer.save_episode(get_subtask(st.subtask).prompt, extras=extras)
                else:
                    writer.discard_episode()
    finally:
        env.close()
    return (out if counts["saved"] else None), counts


def write_labels(root: str | Path, episodes: Sequence[Any]) -> list[Path]:
    """Write label episodes as state-demo files (one per scene seed) under ``root``."""
    from assistron.policies.training.state.demos import seed_file, write_seed_file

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
    from assistron.policies.training.state.train import StateTrainConfig, train_state_prior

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
