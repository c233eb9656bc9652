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
