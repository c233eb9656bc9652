"""Helpers of the robot tests (importable as ``robots.helpers``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ASSISTRON = str(Path(sys.executable).parent / "assistron")

_PID = os.getpid()
HOST = f"127.{(_PID >> 16) % 250 + 2}.{(_PID >> 8) & 255}.{_PID % 250 + 2}"
"""The loopback address this test process's franky-sims serve on (libfranka's port is fixed,
1337): its own, so two test runs on one machine never meet each other's simulator."""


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
        f"franka:{HOST}",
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
