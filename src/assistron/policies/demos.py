"""Record scripted-expert demonstrations for training the embedded policy.

Runs the simulator's scripted expert (:mod:`assistron.sim.expert`, which alone reads privileged
object poses) through the whole scene-recovery sequence for each seed and saves every sub-task
as its own episode with its canonical prompt, in the LeRobot-v3-like layout of
:mod:`assistron.sim.recording`. Frame ``k`` pairs the observation *before* step ``k`` with the
action applied at step ``k``. Only sub-tasks the expert actually completed are kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def record_expert_demos(
    root: str | Path,
    seeds: Sequence[int],
    subtasks: Sequence[str] | None = None,
    progress: bool = True,
    image_size: int = 224,
) -> dict[str, Any]:
    """Record expert episodes for ``seeds`` into ``root`` (appends); returns counts per sub-task."""
    import gymnasium as gym
    from tqdm import tqdm

    import assistron.sim  # registers the env id
    from assistron.sim import tasks as T
    from assistron.sim.env import EnvConfig
    from assistron.sim.expert import Expert
    from assistron.sim.recording import EpisodeWriter, default_features

    names = tuple(subtasks) if subtasks is not None else T.SUBTASKS
    env = gym.make(assistron.sim.ENV_ID, config=EnvConfig(image_size=image_size)).unwrapped
    shape = (image_size, image_size, 3)
    counts: dict[str, int] = dict.fromkeys(names, 0)
    failed: dict[str, int] = dict.fromkeys(names, 0)
    with EpisodeWriter(root, fps=15, features=default_features(shape)) as writer:
        for seed in tqdm(list(seeds), desc="expert demos", disable=not progress):
            obs, info = env.reset(seed=int(seed))
            expert = Expert(env)
            stop = False
            for name in names:
                for step in getattr(expert, name)():
                    writer.add_frame(
                        {
                            "observation.images.exterior": obs["exterior_image"],
                            "observation.images.wrist": obs["wrist_image"],
                            "observation.state": np.concatenate(
                                [obs["joint_position"], obs["gripper_position"]]
                            ).astype(np.float32),
                            "action": np.asarray(step.action, np.float32),
                            "gripper_state": obs["gripper_position"].astype(np.float32),
                            "control_mode": "EXPERT",
                        }
                    )
                    obs, _, term, trunc, info = env.step(step.action)
                    if term or trunc:
                        stop = info["termination_reason"] != "success"
                        break
                if info["success"].get(name, False) and writer.num_buffered_frames > 0:
                    writer.save_episode(
                        T.PROMPTS[name], extras={"seed": int(seed), "subtask": name}
                    )
                    counts[name] += 1
                else:
                    writer.discard_episode()
                    failed[name] += 1
                if stop:
                    break
    env.close()
    return {"saved": counts, "failed": failed, "root": str(root)}
