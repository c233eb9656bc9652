"""Replay one fixture case through the current system (shared by the tests and record.py).

Free running, a case is a chaotic simulation: a 1e-7 difference in one float32 chunk (another
CPU's kernels) grows to 0.1 rad/s within a hundred ticks. *Teacher-forced*, every tick starts
from the recorded physics state (``SimRobot.restore``; the loop, the user, the arbiter and the
safety filter keep their own state), so a difference cannot grow: what is compared is each
tick's decisions given the same state.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from assistron.assembly.system import Models
from assistron.experiments.harness import EpisodeSpec, build_episode
from assistron.sim.env import EnvSnapshot
from assistron.users.profiles import population
from assistron.util.files import read_npz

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


@dataclass
class Trace:
    """One replay: per tick the decisions (``rows``: mode, replanned, executed, p_it) and the
    env's snapshot before the tick; the success and qpos at the end."""

    rows: list[dict] = field(default_factory=list)
    snapshots: list[EnvSnapshot] = field(default_factory=list)
    success: dict = field(default_factory=dict)
    qpos: list[float] = field(default_factory=list)


def case_name(case: dict) -> str:
    return f"{case['method']}-{case['blending']}"


def replay(
    case: dict, forced: Sequence[EnvSnapshot] | None = None, ticks: int | None = None
) -> Trace:
    """Run ``case`` (free, or teacher-forced from the ``forced`` snapshots) for its ticks
    (or the first ``ticks``)."""
    torch.set_num_threads(int(os.environ.get("REGRESSION_TORCH_THREADS", "1")))
    user = population(17, seed=SEED)[0]
    assert user.name == USER
    spec = EpisodeSpec(
        case["method"], user, SEED, tuple(case["subtasks"]), case["blending"], 420.0, case["prompt"]
    )
    system = build_episode(spec, Models())
    trace = Trace()
    try:
        loop, robot = system.loop, system.robot
        loop.reset(seed=spec.seed)
        for t in range(case["ticks"] if ticks is None else ticks):
            if forced is not None:
                if t >= len(forced):
                    break
                loop.observe(robot.restore(forced[t]))
            trace.snapshots.append(system.env.snapshot())
            rec = loop.step()
            trace.rows.append(
                {
                    "executed": [float(x) for x in rec.executed],
                    "mode": rec.mode.value,
                    "p_it": rec.p_it,
                    "replanned": rec.replanned,
                }
            )
            if loop.done:
                break
        trace.success = dict(loop.info.get("success", {}))
        trace.qpos = system.env.data.qpos.tolist()
        return trace
    finally:
        system.close()


@dataclass(frozen=True)
class Tolerance:
    """How far a tick's continuous outputs may differ from the fixture (derived in
    ``test_regression``'s docstring); the decisions (mode, replanned, whether ``p_it`` was
    evaluated) must be equal."""

    executed: float
    p_it: float


TOLERANCE = Tolerance(executed=1e-4, p_it=1e-4)
"""The tolerance of the behaviour test (derived in ``test_regression``'s docstring)."""

KIND = "assistron-behaviour-fixture"
VARIANTS = {  # child-process environments whose torch kernels differ from the default path
    "2 threads": {"REGRESSION_TORCH_THREADS": "2"},
    "ATen default kernels": {"ATEN_CPU_CAPABILITY": "default"},
    "oneDNN SSE4.1": {"ONEDNN_MAX_CPU_ISA": "SSE41"},
    "all three": {
        "REGRESSION_TORCH_THREADS": "2",
        "ATEN_CPU_CAPABILITY": "default",
        "ONEDNN_MAX_CPU_ISA": "SSE41",
    },
}


def npz_path(json_path: Path) -> Path:
    return json_path.with_suffix(".npz")


def snapshots(arrays: dict[str, np.ndarray], name: str) -> list[EnvSnapshot]:
    """The teacher-forcing snapshots of case ``name`` from the fixture's arrays."""
    state, steps, closed = (arrays[f"{name}/{k}"] for k in ("state", "steps", "gripper_closed"))
    return [EnvSnapshot(s, int(n), bool(c)) for s, n, c in zip(state, steps, closed, strict=True)]


def load(json_path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A fixture's JSON and its snapshot arrays."""
    meta = json.loads(json_path.read_text())
    arrays = read_npz(npz_path(json_path), KIND, 1, "behaviour fixture", "; re-record it")
    return meta, arrays


def first_difference(got: Sequence[dict], want: Sequence[dict], tol: Tolerance) -> str | None:
    """The first tick whose decisions differ from the fixture's, said in words; None if all
    agree (and the runs have the same length)."""
    for i, (g, w) in enumerate(zip(got, want, strict=False)):
        for key in ("mode", "replanned"):
            if g[key] != w[key]:
                return f"tick {i}: {key} {g[key]!r}, the fixture has {w[key]!r}"
        if (g["p_it"] is None) != (w["p_it"] is None):
            return f"tick {i}: p_it {g['p_it']!r}, the fixture has {w['p_it']!r}"
        if g["p_it"] is not None and abs(g["p_it"] - w["p_it"]) > tol.p_it:
            return f"tick {i}: p_it {g['p_it']:.9f}, the fixture has {w['p_it']:.9f}"
        diff = np.abs(np.subtract(g["executed"], w["executed"]))
        if diff.max() > tol.executed:
            j = int(diff.argmax())
            return (
                f"tick {i}: executed action [{j}] {g['executed'][j]:.9f}, the fixture has "
                f"{w['executed'][j]:.9f} (|diff| {diff.max():.2e} > {tol.executed:.0e})"
            )
    if len(got) != len(want):
        return f"{len(got)} ticks, the fixture has {len(want)}"
    return None


def max_deviation(got: Sequence[dict], want: Sequence[dict]) -> dict[str, float]:
    """The largest executed-action and p_it differences over the ticks both runs have."""
    ex = pi = 0.0
    for g, w in zip(got, want, strict=False):
        ex = max(ex, float(np.abs(np.subtract(g["executed"], w["executed"])).max()))
        if g["p_it"] is not None and w["p_it"] is not None:
            pi = max(pi, abs(g["p_it"] - w["p_it"]))
    return {"executed": ex, "p_it": pi}
