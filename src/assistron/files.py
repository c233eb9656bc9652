"""Crash-safe file writes: a temporary ``<name>.tmp-<pid>`` beside the target, fsync, then
``os.replace``, so a reader sees the old file or the whole new one, never a torn one.

One home for the recorder (``sim.recording``) and the frame cache (``policies.data``); both
also clean up ``*.tmp-*`` files that a killed process left, which is why the name is fixed.
"""

from __future__ import annotations

import os
from pathlib import Path


def tmp_name(path: Path) -> Path:
    """The temporary name this process writes ``path`` under before moving it in place."""
    return path.with_name(f"{path.name}.tmp-{os.getpid()}")


def fsync_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and fsync it."""
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def fsync_path(path: Path) -> None:
    """fsync an existing file or folder by path (for a folder: make renames in it durable
    across power loss; SIGKILL safety does not need it)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """``data`` to ``path`` through :func:`tmp_name` and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    fsync_write(tmp, data)
    os.replace(tmp, path)
