"""Replay one fixture case through the current system (shared by the test and record.py)."""

import torch

from assistron.experiments.harness import EpisodeSpec, build_episode
from assistron.system import Models
from assistron.users.profiles import population

SEED, USER = 100, "user00"
CASES = [
    # (method, blending, ticks, subtasks, initial prompt): as recorded in fixture_v1
    ("direct", "posterior", 300, ("open_drawer", "grape_in_drawer"), ""),
    ("vla", "posterior", 300, ("open_drawer", "grape_in_drawer"), ""),
    ("assistron", "posterior", 450, ("open_drawer", "grape_in_drawer"), ""),
    ("assist_only", "posterior", 150, ("grape_in_drawer",), "put the grape in the drawer"),
    ("assist_only", "linear", 100, ("grape_in_drawer",), "put the grape in the drawer"),
    ("assist_only", "diffusion", 100, ("grape_in_drawer",), "put the grape in the drawer"),
    ("assist_only", "direct", 100, ("grape_in_drawer",), "put the grape in the drawer"),
]


def replay(case: dict) -> tuple[list[dict], dict, list[float]]:
    torch.set_num_threads(1)
    user = population(17, seed=SEED)[0]
    assert user.name == USER
    spec = EpisodeSpec(
        case["method"], user, SEED, tuple(case["subtasks"]), case["blending"], 420.0, case["prompt"]
    )
    system = build_episode(spec, Models())
    try:
        loop = system.loop
        loop.reset(seed=spec.seed)
        rows = []
        for _ in range(case["ticks"]):
            rec = loop.step()
            rows.append(
                {
                    "executed": rec.executed,
                    "mode": rec.mode.value,
                    "p_it": rec.p_it,
                    "replanned": rec.replanned,
                }
            )
            if loop.done:
                break
        return rows, dict(loop.info.get("success", {})), system.env.data.qpos.tolist()
    finally:
        system.close()
