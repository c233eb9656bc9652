"""A sweep's record in the repository: each finished episode, small, as it completes.

``--record DIR`` (e.g. ``benchmarks/results/NAME``) keeps each episode's result, whole
(timeline and executed chunks included), the moment it is written, gzip-compressed, as
``DIR/episodes/<key>.json.gz``; a later run, on a fresh clone or after a crash, resumes the
sweep from it. Before a sweep starts, :func:`restore` copies each recorded episode whose result
the ``--out`` folder lacks back into it, and refuses a record that ran another variant.
``DIR/sweep.json`` names the machine and its load at each run's start and end. Sizes, and why
sweeps that keep their chunks are not recorded in the repository: ``docs/decisions.md``.
"""

from __future__ import annotations

import gzip
import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from assistron.errors import ConfigError, DataError
from assistron.util.files import atomic_write_bytes

SUFFIX = ".json.gz"


def record_path(record: Path, key: str) -> Path:
    """Where a record keeps episode ``key``."""
    return Path(record) / "episodes" / f"{key}{SUFFIX}"


def write(record: Path, key: str, result: dict[str, Any]) -> None:
    """Episode ``key``'s result into the record, crash-safely (``mtime=0``: the same result
    gives the same bytes, so re-recording it is no change to commit)."""
    data = json.dumps(result, separators=(",", ":")).encode()
    atomic_write_bytes(record_path(record, key), gzip.compress(data, 9, mtime=0))


def read(path: Path) -> dict[str, Any]:
    """One recorded episode; a :class:`DataError` naming the file if it is damaged."""
    try:
        return json.loads(gzip.decompress(Path(path).read_bytes()))
    except (OSError, EOFError, ValueError) as exc:
        raise DataError(
            f"{path}: not a readable episode record ({exc}); delete it and rerun the sweep "
            "to run that episode again"
        ) from exc


def recorded(record: Path) -> set[str]:
    """The keys of the episodes in the record."""
    folder = Path(record) / "episodes"
    return {p.name.removesuffix(SUFFIX) for p in folder.glob(f"*{SUFFIX}")}


def restore(
    record: Path,
    out_dir: Path,
    wanted: Iterable[str],
    expected: Callable[[str], dict[str, Any]],
) -> int:
    """Copy the recorded episodes among ``wanted`` that ``out_dir`` lacks into it; return how
    many. ``expected(key)``: the protocol that episode would run with now; a recorded one that
    ran with another is refused, naming the fields that differ and the fix."""
    from assistron.experiments.harness import result_path, write_json_atomic

    have = recorded(record)
    count = 0
    for key in sorted(set(wanted) & have):
        result = read(record_path(record, key))
        check_protocol(key, result.get("protocol", {}), expected(key), record)
        target = result_path(out_dir, key)
        if not target.exists():
            write_json_atomic(target, result)
            count += 1
    return count


def check_protocol(key: str, got: dict[str, Any], want: dict[str, Any], record: Path) -> None:
    """The recorded protocol ``got`` agrees with ``want`` on every field ``want`` names."""
    differ = [
        f"{k}: recorded {got.get(k)!r}, now {v!r}" for k, v in want.items() if got.get(k) != v
    ]
    if differ:
        raise ConfigError(
            f"{record}: episode {key} was recorded with another variant ({'; '.join(differ)}); "
            "record this variant in another folder (--record), or rerun with the recorded flags"
        )


def note_run(record: Path, phase: str, argv: list[str] | None = None) -> None:
    """Append this run's ``phase`` (start / end) with the machine, its load and the command to
    ``record/sweep.json``."""
    from assistron.util.machine import cpu_name

    path = Path(record) / "sweep.json"
    try:
        log = json.loads(path.read_text())
    except (OSError, ValueError):
        log = {"runs": []}
    entry = {
        "phase": phase,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "episodes_recorded": len(recorded(record)),
    }
    if phase == "start":
        entry["command"] = " ".join(sys.argv if argv is None else argv)
    log.setdefault("runs", []).append(entry)
    atomic_write_bytes(path, (json.dumps(log, indent=1) + "\n").encode())
