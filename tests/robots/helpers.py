"""Helpers of the robot tests (importable as ``robots.helpers``)."""

from __future__ import annotations

from pathlib import Path


def camera_flags(videos: dict[str, Path], **options: str) -> list[str]:
    flags = []
    for view, path in videos.items():
        extra = options.get(view, "")
        flags += ["--camera", f"{view}=file:{path}{extra}"]
    return flags
