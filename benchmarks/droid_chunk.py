"""Record a DROID-scale chunk: 45 steps (3 s at 15 Hz) of the simulated table's scripted expert
putting the avocado in the box (seed 0), the window of the episode with the largest mean joint
speed, written in DROID's action units (a joint velocity of 1.0 = 3 rad/s; the gripper 0 open
.. 1 closed) to ``benchmarks/data/droid_chunk.json``. ``benchmarks/robot.py`` and
``tests/robots/test_droid_execution.py`` execute it on franky-sim. Deterministic:

    .venv/bin/python benchmarks/droid_chunk.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "data" / "droid_chunk.json"
STEPS = 45
SUBTASK = "avocado_in_box"


def record(seed: int = 0) -> dict:
    from assistron.core.action_space import DROID_RAD_PER_S
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.expert import solve

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    try:
        env.reset(seed=seed)
        actions, phases = [], []
        for step in solve(env, SUBTASK):
            env.step(step.action)
            actions.append(np.asarray(step.action, dtype=np.float64))
            phases.append(step.phase)
    finally:
        env.close()
    a = np.array(actions)
    speed = np.abs(a[:, :7]).max(axis=1)
    start = max(range(len(a) - STEPS), key=lambda i: float(speed[i : i + STEPS].mean()))
    window = a[start : start + STEPS].copy()
    window[:, :7] /= DROID_RAD_PER_S
    return {
        "about": f"the scripted expert's {SUBTASK} on the simulated table (seed {seed}), steps "
        f"{start}..{start + STEPS - 1} of {len(a)} ({phases[start]} .. {phases[start + STEPS - 1]})"
        ", in DROID's units: joint velocity 1.0 = 3 rad/s, gripper 0 open .. 1 closed",
        "fps": 15,
        "max_abs_joint": float(np.abs(window[:, :7]).max()),
        "actions": np.round(window, 6).tolist(),
    }


def main() -> int:
    doc = record()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT, json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT}: {len(doc['actions'])} steps, max |v| {doc['max_abs_joint']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
