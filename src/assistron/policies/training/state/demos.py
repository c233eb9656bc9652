"""Image-free expert demonstrations for the privileged-state prior (no rendering, fast).

The scripted expert (:mod:`assistron.sim.expert`) runs through the scene-recovery sequence on
seeded scenes, exactly as :func:`assistron.policies.training.demos.record_expert_demos` does for the
embedded policy (same scene distributions ``default | broad | dr | mixed``, same DART recovery
noise on the executed joint velocities with the clean expert action as the label, only
sub-tasks the expert completed are kept), but with both cameras switched off. Per frame it
stores the proprioceptive state, the PRIVILEGED object poses (``object_poses``, (5, 7)) the
state prior is conditioned on, and the clean expert action; per episode the canonical prompt
and the sub-task.

One ``.npz`` per seed (``seed_NNNNN.npz``, written through a temporary file and a rename), so
an interrupted recording resumes where it stopped and never leaves half a file. The held-out
evaluation seeds (:data:`HELD_OUT_SEEDS`) are refused.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistron.errors import DataError, MissingFileError
from assistron.util.files import read_npz, write_npz

_log = logging.getLogger(__name__)

HELD_OUT_SEEDS: frozenset[int] = frozenset([*range(20), *range(100, 117), *range(200, 217)])
"""Seeds never recorded for training: closed-loop evaluation (0-19) and the experiments'
scenes (100-116, 200-216)."""

FILE_FORMAT = "assistron.policies.training.state.demos"
FILE_VERSION = 1


@dataclass
class StateEpisode:
    """One sub-task demonstration without images.

    ``state`` (T, 8): 7 joint angles + measured gripper; ``object_poses`` (T, 5, 7): privileged
    world poses (``x y z qw qx qy qz``) of grape, avocado, marker, toothpaste, drawer handle;
    ``action`` (T, 8): the clean expert action (7 joint velocities rad/s + gripper 0..1).
    """

    state: np.ndarray
    object_poses: np.ndarray
    action: np.ndarray
    prompt: str
    subtask: str
    seed: int
    scenes: str
    dart_noise: float

    def __post_init__(self) -> None:
        t = len(self.action)
        if t == 0:
            raise DataError(f"episode {self.subtask!r} (seed {self.seed}) has no frames")
        if self.state.shape != (t, 8) or self.object_poses.shape[0] != t:
            raise DataError(
                f"episode {self.subtask!r} (seed {self.seed}): state {self.state.shape}, "
                f"object_poses {self.object_poses.shape} and action {self.action.shape} differ"
            )

    def __len__(self) -> int:
        return len(self.action)


def check_training_seeds(seeds: Sequence[int]) -> list[int]:
    """``seeds`` as ints, refusing any held-out evaluation seed (ValueError names them)."""
    seeds = [int(s) for s in seeds]
    bad = sorted(set(seeds) & HELD_OUT_SEEDS)
    if bad:
        raise ValueError(
            f"seeds {bad} are held out for evaluation (0-19, 100-116, 200-216); record training "
            "demonstrations on other seeds (the shipped policies use 1000-1039 and 2000-2139)"
        )
    return seeds


def seed_file(root: str | Path, seed: int) -> Path:
    """Where the demonstrations of ``seed`` live under ``root``."""
    return Path(root) / f"seed_{int(seed):05d}.npz"


def seed_files(root: str | Path) -> list[Path]:
    """The finished per-seed files under ``root`` (temporary files of a running recorder are
    left out), in seed order."""
    return sorted(f for f in Path(root).glob("seed_*.npz") if _SEED_FILE.fullmatch(f.name))


_SEED_FILE = re.compile(r"seed_\d{5}\.npz")


def record_state_demos(
    root: str | Path,
    seeds: Sequence[int],
    subtasks: Sequence[str] | None = None,
    randomization: str = "default",
    dart_noise: float = 0.0,
    noise_seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Record image-free expert demonstrations for ``seeds`` into ``root`` (one file per seed;
    seeds already recorded there are skipped). Returns counts per sub-task over all ``seeds``
    (``saved``, ``failed``: the expert did not complete it, ``absent``: randomization left the
    object out) plus ``frames`` and ``skipped_existing``.

    ``randomization`` and ``dart_noise`` as in
    :func:`assistron.policies.training.demos.record_expert_demos` (the DART noise of seed ``s``
    is drawn from ``default_rng([noise_seed, s])``).
    """
    import gymnasium as gym
    from tqdm import tqdm

    import assistron.sim  # registers the env id
    from assistron.policies.training.demos import SCENE_DISTRIBUTIONS, scene_distribution
    from assistron.sim import subtasks as sim_subtasks
    from assistron.sim.env import EnvConfig

    seeds = check_training_seeds(seeds)
    names = (
        sim_subtasks.check_names(subtasks) if subtasks is not None else sim_subtasks.subtask_names()
    )
    if dart_noise < 0 or not np.isfinite(dart_noise):
        raise ValueError(f"dart_noise must be a finite value >= 0 rad/s, got {dart_noise}")
    scenes_for = scene_distribution(randomization)
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    env_cfg = EnvConfig(image_size=16, render_exterior=False, render_wrist=False)
    env = gym.make(assistron.sim.ENV_ID, config=env_cfg).unwrapped
    skipped = 0
    try:
        for seed in tqdm(seeds, desc="state demos", disable=not progress):
            path = seed_file(root, seed)
            if path.is_file():
                skipped += 1
                continue
            kind = scenes_for(seed)
            env.config.randomization = SCENE_DISTRIBUTIONS[kind]()
            rng = np.random.default_rng([int(noise_seed), seed])
            episodes, attempts = _record_seed(env, seed, names, kind, dart_noise, rng)
            write_seed_file(path, episodes, attempts)
            _log.info(
                "seed %d: %d episodes, %d frames",
                seed,
                len(episodes),
                sum(len(e) for e in episodes),
            )
    finally:
        env.close()
    summary = summarize_recording(root, seeds, names)
    summary.update(
        {
            "randomization": randomization,
            "dart_noise": float(dart_noise),
            "skipped_existing": skipped,
        }
    )
    return summary


@dataclass
class _Frames:
    """One attempt's per-frame state, object poses and clean expert action."""

    states: list[np.ndarray] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)

    def add(self, obs: dict[str, Any], action: np.ndarray) -> None:
        self.states.append(np.concatenate([obs["joint_position"], obs["gripper_position"]]))
        self.poses.append(obs["object_poses"])
        self.actions.append(np.asarray(action, np.float32))


def _record_seed(
    env: Any,
    seed: int,
    names: Sequence[str],
    kind: str,
    dart_noise: float,
    rng: np.random.Generator,
) -> tuple[list[StateEpisode], list[tuple[str, str]]]:
    """The episodes of one seed and what happened to each sub-task attempt."""
    from assistron.policies.training.demos import run_expert_subtask
    from assistron.sim import subtasks as sim_subtasks
    from assistron.sim.expert import Expert, ObjectAbsent

    obs, info = env.reset(seed=seed)
    expert = Expert(env)
    episodes: list[StateEpisode] = []
    attempts: list[tuple[str, str]] = []
    for name in names:
        frames = _Frames()
        try:
            obs, info, stop = run_expert_subtask(
                env, expert, name, obs, info, frames.add, rng, dart_noise
            )
        except ObjectAbsent:  # domain randomization left this object out
            attempts.append((name, "absent"))
            continue
        if info["success"].get(name, False) and frames.actions:
            episodes.append(
                StateEpisode(
                    np.asarray(frames.states, np.float32),
                    np.asarray(frames.poses, np.float32),
                    np.asarray(frames.actions, np.float32),
                    sim_subtasks.get_subtask(name).prompt,
                    name,
                    seed,
                    kind,
                    float(dart_noise),
                )
            )
            attempts.append((name, "saved"))
        else:
            attempts.append((name, "failed"))
        if stop:
            break
    return episodes, attempts


def write_seed_file(
    path: str | Path, episodes: Sequence[StateEpisode], attempts: Sequence[tuple[str, str]]
) -> Path:
    """Write one seed's episodes as a plain-array ``.npz`` (no pickles) through a temp file."""
    path = Path(path)
    lengths = np.array([len(e) for e in episodes], np.int64)

    def cat(key: str, shape: tuple[int, ...]) -> np.ndarray:
        if not episodes:
            return np.zeros((0, *shape), np.float32)
        return np.concatenate([getattr(e, key) for e in episodes]).astype(np.float32)

    arrays = {
        "state": cat("state", (8,)),
        "object_poses": cat("object_poses", (5, 7)),
        "action": cat("action", (8,)),
        "episode_length": lengths,
        "prompt": np.array([e.prompt for e in episodes], dtype=np.str_).reshape(-1),
        "subtask": np.array([e.subtask for e in episodes], dtype=np.str_).reshape(-1),
        "seed": np.array([e.seed for e in episodes], np.int64),
        "scenes": np.array([e.scenes for e in episodes], dtype=np.str_).reshape(-1),
        "dart_noise": np.array([e.dart_noise for e in episodes], np.float64),
        "attempt_subtask": np.array([a[0] for a in attempts], dtype=np.str_).reshape(-1),
        "attempt_result": np.array([a[1] for a in attempts], dtype=np.str_).reshape(-1),
    }
    write_npz(path, FILE_FORMAT, FILE_VERSION, arrays)
    return path


def _read_file(path: Path) -> tuple[list[StateEpisode], list[tuple[str, str]]]:
    data = read_npz(path, FILE_FORMAT, FILE_VERSION, "state-demo", "; re-record it")
    ends = np.cumsum(data["episode_length"])
    if len(ends) and ends[-1] != len(data["action"]):
        raise DataError(f"{path}: episode lengths do not add up to the frames; re-record it")
    episodes = []
    for i, (end, n) in enumerate(zip(ends, data["episode_length"], strict=True)):
        sl = slice(int(end - n), int(end))
        episodes.append(
            StateEpisode(
                data["state"][sl],
                data["object_poses"][sl],
                data["action"][sl],
                str(data["prompt"][i]),
                str(data["subtask"][i]),
                int(data["seed"][i]),
                str(data["scenes"][i]),
                float(data["dart_noise"][i]),
            )
        )
    attempts = list(
        zip(data["attempt_subtask"].tolist(), data["attempt_result"].tolist(), strict=True)
    )
    return episodes, attempts


def read_state_demos(roots: str | Path | Sequence[str | Path]) -> list[StateEpisode]:
    """Every episode under the recording folder(s) ``roots``, in seed order."""
    if isinstance(roots, str | Path):
        roots = [roots]
    out: list[StateEpisode] = []
    for root in roots:
        files = seed_files(root)
        if not files:
            raise MissingFileError(
                f"no state demonstrations under {root}: record them first "
                "(assistron.policies.state.record_state_demos or benchmarks/state_prior.py)"
            )
        for f in files:
            out.extend(_read_file(f)[0])
    held = sorted({e.seed for e in out} & HELD_OUT_SEEDS)
    if held:
        raise DataError(f"the demonstrations include held-out evaluation seeds {held}")
    return out


def summarize_recording(
    root: str | Path, seeds: Sequence[int] | None = None, subtasks: Sequence[str] | None = None
) -> dict[str, Any]:
    """Counts per sub-task (saved / failed / absent), episodes and frames of a recording."""
    files = seed_files(root)
    if seeds is not None:
        want = {seed_file(root, s).name for s in seeds}
        files = [f for f in files if f.name in want]
    counts: dict[str, dict[str, int]] = {k: {} for k in ("saved", "failed", "absent")}
    frames = 0
    for f in files:
        episodes, attempts = _read_file(f)
        frames += sum(len(e) for e in episodes)
        for name, result in attempts:
            counts[result][name] = counts[result].get(name, 0) + 1
    if subtasks is not None:
        counts = {k: {n: v.get(n, 0) for n in subtasks} for k, v in counts.items()}
    return {"root": str(root), "seeds": len(files), "frames": frames, **counts}
