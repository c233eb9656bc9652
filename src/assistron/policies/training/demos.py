"""Record scripted-expert demonstrations for training the embedded policy.

Runs the simulator's scripted expert (:mod:`assistron.sim.expert`, which alone reads privileged
object poses) through the whole scene-recovery sequence for each seed and saves every completed
sub-task as its own episode with its canonical prompt, in the layout of
:mod:`assistron.recording`. Frame ``k`` pairs the observation *before* step ``k`` with the
action applied at step ``k``. ``randomization`` picks the scene distribution per seed:
``"default"`` (the paper's table), ``"broad"`` (:meth:`RandomizationConfig.broad`), ``"dr"`` (the
wide preset) or ``"mixed"`` (every third seed ``"dr"``, the others ``"broad"``); ``dart_noise``
(rad/s) adds Gaussian noise to the executed joint velocities while the clean expert action is
recorded as the label. Why (DART, broad data): ``docs/decisions.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistron.sim.randomization import RandomizationConfig


def record_expert_demos(
    root: str | Path,
    seeds: Sequence[int],
    subtasks: Sequence[str] | None = None,
    progress: bool = True,
    image_size: int = 224,
    randomization: str = "default",
    dart_noise: float = 0.0,
    noise_seed: int = 0,
) -> dict[str, Any]:
    """Record expert episodes for ``seeds`` into ``root`` (appends); returns counts per sub-task.

    ``randomization``: ``default`` | ``broad`` | ``dr`` | ``mixed`` (see the module docstring).
    ``dart_noise``: std (rad/s) of the noise added to executed joint velocities (labels clean).
    """
    import gymnasium as gym
    from tqdm import tqdm

    import assistron.sim  # registers the env id
    from assistron.recording import EpisodeWriter, default_features
    from assistron.sim import subtasks as sim_subtasks
    from assistron.sim.env import EnvConfig

    names = (
        sim_subtasks.check_names(subtasks) if subtasks is not None else sim_subtasks.subtask_names()
    )
    if dart_noise < 0 or not np.isfinite(dart_noise):
        raise ValueError(f"dart_noise must be a finite value >= 0 rad/s, got {dart_noise}")
    scenes_for = scene_distribution(randomization)
    env = gym.make(assistron.sim.ENV_ID, config=EnvConfig(image_size=image_size)).unwrapped
    rng = np.random.default_rng(noise_seed)
    shape = (image_size, image_size, 3)
    tally = {k: dict.fromkeys(names, 0) for k in ("saved", "failed", "absent")}
    with EpisodeWriter(root, fps=15, features=default_features(shape)) as writer:
        for seed in tqdm(list(seeds), desc="expert demos", disable=not progress):
            kind = scenes_for(int(seed))
            env.config.randomization = SCENE_DISTRIBUTIONS[kind]()
            _record_seed(env, writer, names, int(seed), kind, rng, dart_noise, tally)
    env.close()
    return {
        **tally,
        "root": str(root),
        "randomization": randomization,
        "dart_noise": float(dart_noise),
    }


def _record_seed(
    env: Any,
    writer: Any,
    names: Sequence[str],
    seed: int,
    kind: str,
    rng: np.random.Generator,
    dart_noise: float,
    tally: dict[str, dict[str, int]],
) -> None:
    """One scene's sub-tasks in order, each a saved episode when the expert succeeds."""
    from assistron.sim import subtasks as sim_subtasks
    from assistron.sim.expert import Expert, ObjectAbsent

    obs, info = env.reset(seed=seed)
    expert = Expert(env)
    stop = False
    for name in names:
        try:
            obs, info, stop = run_expert_subtask(
                env,
                expert,
                name,
                obs,
                info,
                lambda o, a: writer.add_frame(demo_frame(o, a)),
                rng,
                dart_noise,
            )
        except ObjectAbsent:  # domain randomization left this object out
            writer.discard_episode()
            tally["absent"][name] += 1
            continue
        if info["success"].get(name, False) and writer.num_buffered_frames > 0:
            writer.save_episode(
                sim_subtasks.get_subtask(name).prompt,
                extras={
                    "seed": seed,
                    "subtask": name,
                    "scenes": kind,
                    "dart_noise": float(dart_noise),
                },
            )
            tally["saved"][name] += 1
        else:
            writer.discard_episode()
            tally["failed"][name] += 1
        if stop:
            break


def run_expert_subtask(
    env: Any,
    expert: Any,
    name: str,
    obs: dict[str, Any],
    info: dict[str, Any],
    record: Callable[[dict[str, Any], np.ndarray], None],
    rng: np.random.Generator,
    dart_noise: float,
) -> tuple[dict[str, Any], dict[str, Any], bool]:
    """The expert's routine for sub-task ``name``: ``record(obs, clean_action)`` at each step,
    while the executed action carries the DART noise (std ``dart_noise`` rad/s on the joint
    velocities). Returns the last observation, the last info and whether the episode ended
    other than in success; ObjectAbsent from the expert when the scene lacks the object."""
    from assistron.sim.subtasks import get_subtask

    stop = False
    for step in get_subtask(name).routine(expert, name):
        record(obs, step.action)
        executed = step.action
        if dart_noise > 0:
            executed = step.action.copy()
            executed[:7] += rng.normal(0.0, dart_noise, 7).astype(np.float32)
        obs, _, term, trunc, info = env.step(executed)
        if term or trunc:
            stop = info["termination_reason"] != "success"
            break
    return obs, info, stop


def demo_frame(obs: dict[str, np.ndarray], action: np.ndarray) -> dict[str, Any]:
    """One recorded frame: the observation before the step and the (clean) expert action."""
    return {
        "observation.images.exterior": obs["exterior_image"],
        "observation.images.wrist": obs["wrist_image"],
        "observation.state": np.concatenate(
            [obs["joint_position"], obs["gripper_position"]]
        ).astype(np.float32),
        "action": np.asarray(action, np.float32),
        "gripper_state": obs["gripper_position"].astype(np.float32),
        "control_mode": "EXPERT",
    }


#: Scene distributions by name (``randomization`` argument).
SCENE_DISTRIBUTIONS: dict[str, Callable[[], RandomizationConfig]] = {
    "default": RandomizationConfig,
    "broad": RandomizationConfig.broad,
    "dr": RandomizationConfig.domain_randomized,
}


def scene_distribution(randomization: str) -> Callable[[int], str]:
    """Map a seed to the scene-distribution name used for it (``mixed``: every third ``dr``)."""
    if randomization == "mixed":
        return lambda seed: "dr" if seed % 3 == 0 else "broad"
    if randomization not in SCENE_DISTRIBUTIONS:
        choices = ", ".join([*SCENE_DISTRIBUTIONS, "mixed"])
        raise ValueError(f"unknown randomization {randomization!r}; choose one of {choices}")
    return lambda seed: randomization
