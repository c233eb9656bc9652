"""A Franka driven as the loop drives it, for tests and benchmarks on franky-sim: a recorded
DROID chunk executed through DROID's rule, the safety filter and ``robot.act`` at 15 Hz
(:func:`execute_chunk`), its commanded vs executed joint paths (:func:`path_comparison`), and
:data:`DRIVER`, a client process that drives joint 1 until it is stopped or killed.
``tests/robots/test_droid_execution.py``, ``tests/robots/test_stopping.py`` and
``benchmarks/robot.py`` share them."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

DT = 1 / 15
"""The control period (15 Hz)."""


def read_droid_chunk(path: str | Path) -> np.ndarray:
    """A recorded DROID-scale chunk (``benchmarks/data/droid_chunk.json``, written by
    ``benchmarks/droid_chunk.py``): its actions, (T, 8) in DROID units."""
    return np.asarray(json.loads(Path(path).read_text())["actions"], dtype=np.float64)


DRIVER = """
import sys, time
import numpy as np
from assistron.robots.franka import FrankaOptions, FrankaRobot
execution, speed, host = sys.argv[1], float(sys.argv[2]), sys.argv[3]
robot = FrankaRobot(host, FrankaOptions(gripper=False), execution=execution)
robot.reset()
command = np.array([speed, 0, 0, 0, 0, 0, 0, 0.0])
k = 0
while True:
    start = time.perf_counter()
    step = robot.act(command, 2 / 15)
    k += 1
    if k == 15:
        print("DRIVING", flush=True)
    time.sleep(max(0.0, 1 / 15 - (time.perf_counter() - start)))
"""
"""A client process that drives joint 1 at ``speed`` rad/s through ``FrankaRobot`` at 15 Hz
with ``execution`` until it is stopped or killed (``python -c DRIVER EXECUTION SPEED HOST``); it
prints ``DRIVING`` after its first second."""


def execute_chunk(robot: Any, actions: np.ndarray, speed: float) -> dict[str, np.ndarray]:
    """Run DROID ``actions`` on ``robot`` as the loop does (DROID's rule at ``speed`` to rad/s,
    the safety filter of the robot's spec, ``robot.act`` at 15 Hz) and then 0.5 s of zero
    command. Returns, per step: ``asked`` (the model's rad/s), ``sent`` (after safety), the
    measured joints ``q`` before each step and after the last, and the arm's clock."""
    from assistron.control.safety import SafetyConfig, SafetyFilter
    from assistron.core.action_space import to_robot_units

    safety = SafetyFilter(SafetyConfig.for_robot(robot.spec))
    asked = to_robot_units(actions, "droid", speed)
    step = robot.reset()
    q, clock, sent, prev = [], [], [], np.zeros(robot.spec.dof)
    start = time.perf_counter()
    for k, action in enumerate([*asked, *np.zeros((8, asked.shape[1]))]):
        obs = step.observation
        q.append(np.asarray(obs["joint_position"], dtype=np.float64))
        clock.append(float(obs["robot_time"]))
        now = k * DT
        safety.heartbeat(now)
        command = safety.filter(action[:8], q[-1], prev, now).command
        prev = np.asarray(command[:7], dtype=np.float64)
        sent.append(prev)
        step = robot.act(command, 2 * DT)
        time.sleep(max(0.0, start + (k + 1) * DT - time.perf_counter()))
    q.append(np.asarray(step.observation["joint_position"], dtype=np.float64))
    clock.append(float(step.observation["robot_time"]))
    n = len(asked)
    return {
        "asked": asked[:, :7],
        "sent": np.array(sent[:n]),
        "q": np.array(q),
        "clock": np.array(clock),
    }


def path_comparison(run: dict[str, np.ndarray]) -> dict[str, Any]:
    """Commanded vs executed joint paths of :func:`execute_chunk`: the model's path (DROID's
    targets chained: the start plus one step of every asked velocity), the path the safety
    filter let through, and the measured one, each from the start; the ratio of executed to
    commanded travel per joint (joints whose net travel is under 0.05 rad, there and back, are
    left out) and the largest gaps between the paths."""
    asked, sent, q = run["asked"], run["sent"], run["q"]
    n = len(asked)
    model = np.cumsum(asked * DT, axis=0)
    filtered = np.cumsum(sent * DT, axis=0)
    # a velocity lasts until the next tick on the arm's clock (a simulator behind the wall
    # clock gives each step less time); a position target is one period ahead whatever the clock
    held = np.diff(run["clock"][: n + 1])[:, None]
    on_clock = np.cumsum(sent * held, axis=0)
    measured = q[1 : n + 1] - q[0]
    moving = (np.abs(model[-1]) > 0.05) & (np.abs(filtered[-1]) > 0.05)
    return {
        "steps": n,
        "model_travel_rad": np.round(model[-1], 4).tolist(),
        "after_safety_travel_rad": np.round(filtered[-1], 4).tolist(),
        "executed_travel_rad": np.round(measured[-1], 4).tolist(),
        "after_stop_travel_rad": np.round(q[-1] - q[0], 4).tolist(),
        "executed_over_model": np.round(measured[-1][moving] / model[-1][moving], 3).tolist(),
        "executed_over_safety": np.round(measured[-1][moving] / filtered[-1][moving], 3).tolist(),
        "safety_over_model": np.round(filtered[-1][moving] / model[-1][moving], 3).tolist(),
        "executed_over_safety_on_arm_clock": np.round(
            measured[-1][moving] / on_clock[-1][moving], 3
        ).tolist(),
        "max_gap_to_safety_on_arm_clock_rad": float(np.abs(measured - on_clock).max()),
        "max_gap_to_model_rad": float(np.abs(measured - model).max()),
        "max_gap_to_safety_rad": float(np.abs(measured - filtered).max()),
        "steps_scaled_by_safety": int(np.sum(np.abs(sent - asked).max(axis=1) > 1e-9)),
        "arm_clock_s": float(run["clock"][n] - run["clock"][0]),
        "wall_s": n * DT,
    }
