"""Integrity checks of a recording on disk: every file is read whole, checked against the
digests the writer recorded (``meta/assistron.json``, the episode rows) and parsed
structurally; a truncated, corrupted or inconsistent file raises :class:`RecordingError`
naming the file and the fix, never altered data."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from assistron.recording.schema import (
    _FIX,
    _HIST_PREFIX,
    CODEBASE_VERSION,
    DATA_PATH,
    DATA_SHA,
    DYNAMIC_INFO_KEYS,
    INFO_PATH,
    MARKER_PATH,
    ROW_SHA,
    STATS_SHA,
    TASKS_PATH,
    VIDEO_PATH,
    EpisodeInfo,
    Feature,
    RecordingError,
    _canonical,
    _row_digest,
    _sha256,
    video_sha_key,
)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError as exc:
        raise RecordingError(f"{path} is missing; {_FIX}") from exc
    except OSError as exc:
        raise RecordingError(f"{path} cannot be read ({exc}); {_FIX}") from exc


def _check_sha(data: bytes, want: str | None, path: Path) -> None:
    if want is not None and _sha256(data) != want:
        raise RecordingError(
            f"{path} is corrupted or truncated (its SHA-256 differs from the one recorded in its "
            f"episode row); {_FIX}"
        )


def _load_json(path: Path) -> Any:
    data = _read_bytes(path)
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{path} is not valid JSON ({exc}); {_FIX}") from exc


def _static_info(info: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in info.items() if k not in DYNAMIC_INFO_KEYS}


def _read_info(root: Path) -> dict[str, Any]:
    info = _load_json(root / INFO_PATH)
    if not isinstance(info, dict):
        raise RecordingError(f"{root / INFO_PATH} is not a JSON object; {_FIX}")
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise RecordingError(
            f"{root}: codebase_version {info.get('codebase_version')!r} != v3.0; convert it with "
            "lerobot's convert_dataset_v21_to_v30 or record it again"
        )
    return info


def _parse_features(info: Mapping[str, Any], root: Path) -> dict[str, Feature]:
    try:
        fps = info["fps"]
        if isinstance(fps, bool) or not isinstance(fps, int) or fps < 1:
            raise ValueError(f"fps {fps!r} is not a positive integer")
        return {str(k): Feature.from_json(v) for k, v in info["features"].items()}
    except Exception as exc:  # KeyError, TypeError, ValueError from a malformed info.json
        raise RecordingError(f"{root / INFO_PATH}: malformed ({exc!r}); {_FIX}") from exc


def _read_marker(root: Path, info: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """``meta/assistron.json`` (None for datasets written by others / layout 1), self-checked,
    and ``info``'s static part checked against it."""
    path = root / MARKER_PATH
    if not path.exists():
        return None
    marker = _load_json(path)
    ok = isinstance(marker, dict) and isinstance(marker.get("sha256"), str)
    body = {k: v for k, v in marker.items() if k != "sha256"} if ok else {}
    if not ok or _sha256(_canonical(body)) != marker["sha256"]:
        raise RecordingError(f"{path} is corrupted (self-check failed); {_FIX}")
    first = marker.get("first_verified_episode")
    if not isinstance(first, int) or first < 0 or not isinstance(marker.get("video"), dict):
        raise RecordingError(f"{path}: malformed; {_FIX}")
    if info is not None and _sha256(_canonical(_static_info(info))) != marker.get("info_sha256"):
        raise RecordingError(
            f"{root / INFO_PATH} is corrupted: its fixed part (fps, features, paths) differs from "
            f"the digest in {MARKER_PATH}; {_FIX}"
        )
    return marker


def _parse_parquet(data: bytes, path: Path, columns: list[str] | None = None) -> pa.Table:
    try:
        return pq.read_table(pa.BufferReader(data), columns=columns)
    except Exception as exc:  # ArrowInvalid, OSError, ... from a damaged file
        raise RecordingError(f"{path} is not a readable parquet file ({exc}); {_FIX}") from exc


def _as_int(row: Mapping[str, Any], key: str) -> int:
    v = row[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"{key} is {type(v).__name__}, not int")
    return v


def _parse_row(
    row: dict[str, Any], video_keys: list[str], verified: bool, path: Path
) -> EpisodeInfo:
    """One ``meta/episodes`` row -> EpisodeInfo (RecordingError when damaged or inconsistent)."""
    if verified:
        want = row.get(ROW_SHA)
        if not isinstance(want, str) or _row_digest(row) != want:
            raise RecordingError(f"{path}: episode row is corrupted (digest mismatch); {_FIX}")
    try:
        stats: dict[str, dict[str, np.ndarray]] = {}
        for col, val in row.items():
            if col.startswith("stats/") and val is not None:
                key, stat = col[len("stats/") :].rsplit("/", 1)
                stats.setdefault(key, {})[stat] = np.asarray(val, dtype=np.float64)
            elif col.startswith(_HIST_PREFIX) and val is not None:
                key = col[len(_HIST_PREFIX) :]
                stats.setdefault(key, {})["histogram"] = np.asarray(val, np.int64).reshape(3, 256)
        tasks = row["tasks"]
        if not isinstance(tasks, list) or not tasks or not all(isinstance(t, str) for t in tasks):
            raise TypeError(f"tasks is {tasks!r}, not a list of strings")
        length, start, stop = (
            _as_int(row, k) for k in ("length", "dataset_from_index", "dataset_to_index")
        )
        if length < 1 or stop - start != length or start < 0:
            raise ValueError(f"length {length} != dataset_to_index - dataset_from_index")
        windows, paths = {}, {}
        for k in video_keys:
            lo = float(row[f"videos/{k}/from_timestamp"])
            hi = float(row[f"videos/{k}/to_timestamp"])
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
                raise ValueError(f"video window of {k!r} is [{lo}, {hi})")
            windows[k] = (lo, hi)
            paths[k] = VIDEO_PATH.format(
                video_key=k,
                chunk_index=_as_int(row, f"videos/{k}/chunk_index"),
                file_index=_as_int(row, f"videos/{k}/file_index"),
            )
        extras = json.loads(row["extras"]) if row.get("extras") else {}
        if not isinstance(extras, dict):
            raise TypeError("extras is not a JSON object")
        sha = {}
        if verified:
            sha["data"] = row[DATA_SHA]
            sha.update({k: row[video_sha_key(k)] for k in video_keys})
            if not all(isinstance(v, str) for v in sha.values()):
                raise TypeError("digest columns are not strings")
        task_index = row.get("task_index")
        return EpisodeInfo(
            index=_as_int(row, "episode_index"),
            task=tasks[0],
            task_index=-1 if task_index is None else _as_int(row, "task_index"),
            length=length,
            from_index=start,
            to_index=stop,
            data_path=DATA_PATH.format(
                chunk_index=_as_int(row, "data/chunk_index"),
                file_index=_as_int(row, "data/file_index"),
            ),
            video_paths=paths,
            extras=extras,
            stats=stats,
            sha256=sha,
            video_window=windows,
            stats_sha256=row.get(STATS_SHA) if verified else None,
        )
    except RecordingError:
        raise
    except Exception as exc:  # KeyError, TypeError, ValueError from a malformed row
        raise RecordingError(f"{path}: malformed episode row ({exc!r}); {_FIX}") from exc


def _read_episode_rows(
    root: Path, features: Mapping[str, Feature], marker: Mapping[str, Any] | None
) -> list[EpisodeInfo]:
    """All committed episodes (their ``meta/episodes`` files), sorted and checked."""
    eps: list[EpisodeInfo] = []
    video_keys = [k for k, f in features.items() if f.dtype == "video"]
    first_verified = None if marker is None else int(marker["first_verified_episode"])
    for path in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        table = _parse_parquet(_read_bytes(path), path)
        try:
            rows = table.to_pylist()
        except Exception as exc:
            raise RecordingError(f"{path}: rows do not decode ({exc}); {_FIX}") from exc
        if not rows:
            raise RecordingError(f"{path} holds no episode row; {_FIX}")
        for row in rows:
            index = row.get("episode_index")
            verified = (
                first_verified is not None and isinstance(index, int) and index >= first_verified
            ) or ROW_SHA in row
            eps.append(_parse_row(row, video_keys, verified, path))
    eps.sort(key=lambda e: e.index)
    end = 0
    for i, ep in enumerate(eps):
        if ep.index != i:
            raise RecordingError(
                f"{root}: episode indices are not contiguous at {i} (found {ep.index}); {_FIX}"
            )
        if ep.from_index != end:
            raise RecordingError(
                f"{root}: episode {i} starts at frame {ep.from_index}, expected {end}; {_FIX}"
            )
        end = ep.to_index
    if first_verified is not None and len(eps) > first_verified:
        unverified = [e.index for e in eps[first_verified:] if not e.sha256]
        if unverified:
            raise RecordingError(
                f"{root}: the rows of episode(s) {unverified} lack their digests "
                f"(corrupted column names); {_FIX}"
            )
    return eps


def _tasks_from_rows(root: Path, eps: list[EpisodeInfo]) -> list[str] | None:
    """Tasks by task_index from the (checked) episode rows; None when they cannot say."""
    by_index: dict[int, str] = {}
    for ep in eps:
        if ep.task_index < 0:
            return None
        if by_index.setdefault(ep.task_index, ep.task) != ep.task:
            raise RecordingError(
                f"{root}: task_index {ep.task_index} of episode {ep.index} names two tasks; {_FIX}"
            )
    if sorted(by_index) != list(range(len(by_index))):
        return None
    return [by_index[i] for i in range(len(by_index))]


def _read_tasks(root: Path) -> list[str]:
    path = root / TASKS_PATH
    if not path.exists():
        return []
    table = _parse_parquet(_read_bytes(path), path)
    try:
        order = np.argsort(table.column("task_index").to_numpy())
        tasks = table.column("task").to_pylist()
        return [str(tasks[i]) for i in order]
    except Exception as exc:
        raise RecordingError(f"{path}: malformed task table ({exc!r}); {_FIX}") from exc


def _resolve_tasks(root: Path, eps: list[EpisodeInfo]) -> tuple[list[str], list[EpisodeInfo]]:
    """The task list and the episodes with task_index filled in (upstream rows lack it)."""
    tasks = _tasks_from_rows(root, eps)
    if tasks is not None:
        return tasks, eps
    tasks = _read_tasks(root)
    out = []
    for ep in eps:
        if ep.task not in tasks:
            raise RecordingError(
                f"{root / TASKS_PATH} does not list episode {ep.index}'s task {ep.task!r}; {_FIX}"
            )
        if ep.task_index < 0:
            ep = EpisodeInfo(**{**ep.__dict__, "task_index": tasks.index(ep.task)})
        out.append(ep)
    return tasks, out
