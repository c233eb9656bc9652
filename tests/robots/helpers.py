"""Helpers of the robot tests (importable as ``robots.helpers``)."""

from __future__ import annotations

import sys
from pathlib import Path

ASSISTRON = str(Path(sys.executable).parent / "assistron")


def camera_flags(videos: dict[str, Path], **options: str) -> list[str]:
    flags = []
    for view, path in videos.items():
        extra = options.get(view, "")
        flags += ["--camera", f"{view}=file:{path}{extra}"]
    return flags


def franka_run(
    out: Path, videos: dict[str, Path], script: Path, seconds: float, *extra: str
) -> list[str]:
    """``assistron run`` on franky-sim with file-backed cameras and a scripted gamepad."""
    return [
        ASSISTRON,
        "run",
        "--robot",
        "franka:127.0.0.1",
        "--device",
        "scripted",
        "--script",
        str(script),
        "--no-voice",
        "--viewer",
        "off",
        "--seconds",
        str(seconds),
        "--out",
        str(out),
        *camera_flags(videos),
        *extra,
    ]


DRIVER = """
import sys, time
import numpy as np
from assistron.robots.franka import FrankaOptions, FrankaRobot
execution, speed = sys.argv[1], float(sys.argv[2])
robot = FrankaRobot("127.0.0.1", FrankaOptions(gripper=False), execution=execution)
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
with ``execution`` until it is stopped or killed (``python -c DRIVER EXECUTION SPEED``); it
prints ``DRIVING`` after its first second."""
