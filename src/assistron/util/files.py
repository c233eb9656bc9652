"""Crash-safe file writes: a temporary ``<name>.tmp-<pid>`` beside the target, fsync, then
``os.replace``, so a reader sees the old file or the whole new one, never a torn one.

One home for the recorder (``recording``) and the frame cache (``policies.training.data``); both
also clean up ``*.tmp-*`` files that a killed process left, which is why the name is fixed.
:func:`write_npz` / :func:`read_npz` are the plain-array files (no pickles) with a format name
and version: the state demonstrations and the frozen start states.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from assistron.errors import DataError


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


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8 (a benchmark's JSON, a report)."""
    atomic_write_bytes(Path(path), text.encode("utf-8"))


def write_npz(
    path: Path, kind: str, version: int, arrays: Mapping[str, np.ndarray], compressed: bool = False
) -> None:
    """``arrays`` and their ``format`` (``kind``) and ``version`` as one ``.npz``, written
    crash-safely (:func:`atomic_write_bytes`)."""
    buffer = io.BytesIO()
    save = np.savez_compressed if compressed else np.savez
    save(buffer, allow_pickle=True, format=np.array(kind), version=np.array(version), **arrays)
    atomic_write_bytes(Path(path), buffer.getvalue())


def read_npz(
    path: Path, kind: str, version: int, what: str, fix: str = ""
) -> dict[str, np.ndarray]:
    """The arrays of a file :func:`write_npz` wrote as ``kind`` (never unpickling); a
    :class:`DataError` naming ``what`` the file should be (and ``fix``, e.g. "; re-record it")
    for an unreadable file, another format or a newer version."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:
        raise DataError(f"{path} is not a readable {what} file ({exc}){fix}") from exc
    if str(data.get("format", "")) != kind:
        raise DataError(f"{path} is not a {what} file (format {data.get('format')!r})")
    if int(data["version"]) > version:
        raise DataError(f"{path} has version {int(data['version'])}; upgrade assistron")
    return data
