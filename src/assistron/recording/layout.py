"""What the writer puts in each file of a recording: the data table, ``tasks.parquet``, the
fixed and the per-episode parts of ``info.json``, ``meta/assistron.json`` and the episode row;
and the crash-safe parquet write (temp name, fsync; the caller moves it in place)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from assistron.recording.schema import (
    _ARROW,
    _CODEC_NAMES,
    _HIST_PREFIX,
    CODEBASE_VERSION,
    DATA_PATH,
    DATA_SHA,
    DYNAMIC_INFO_KEYS,
    LAYOUT_VERSION,
    ROW_SHA,
    STATS_SHA,
    VIDEO_PATH,
    Feature,
    VideoConfig,
    _arrow_type,
    _canonical,
    _hf_feature,
    _row_digest,
    _sha256,
    video_sha_key,
)
from assistron.recording.stats import _row_stat
from assistron.util.files import fsync_write, tmp_name


def _write_parquet(path: Path, table: pa.Table) -> str:
    """Write ``table`` to ``path``'s temp name, fsync; returns its SHA-256. The caller does the
    ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="snappy")
    data = sink.getvalue().to_pybytes()
    fsync_write(tmp_name(path), data)
    return _sha256(data)


def _atomic_write_parquet(path: Path, table: pa.Table) -> None:
    _write_parquet(path, table)
    os.replace(tmp_name(path), path)


def _tasks_table(tasks: list[str]) -> pa.Table:
    """tasks.parquet as pandas writes upstream's ``DataFrame({"task_index"}, index=tasks)``."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())]).with_metadata(
        {b"pandas": json.dumps(pandas_meta).encode()}
    )
    return pa.table(
        {"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks)},
        schema=schema,
    )


def data_table(features: Mapping[str, Feature], cols: Mapping[str, np.ndarray]) -> pa.Table:
    """An episode's data file: one column per non-video feature (in ``features``' order), with
    the ``datasets`` schema metadata upstream reads."""
    arrays, fields, hf = [], [], {}
    for k, ft in features.items():
        if ft.dtype == "video":
            continue
        typ = _arrow_type(ft)
        v = cols[k]
        if ft.dtype == "string":
            arr = pa.array(v.tolist(), typ)
        elif ft.shape == (1,):
            arr = pa.array(v.reshape(-1), typ)
        else:
            flat = pa.array(np.ascontiguousarray(v).reshape(-1), _ARROW[ft.dtype])
            arr = pa.FixedSizeListArray.from_arrays(flat, ft.shape[0])
        arrays.append(arr)
        fields.append(pa.field(k, typ))
        hf[k] = _hf_feature(ft)
    meta = {b"huggingface": json.dumps({"info": {"features": hf}}).encode()}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def video_info(ft: Feature, cfg: VideoConfig, fps: int) -> dict[str, Any]:
    """The ``info`` block lerobot 0.7 writes for a video feature."""
    return {
        "video.height": ft.shape[0],
        "video.width": ft.shape[1],
        "video.codec": _CODEC_NAMES.get(cfg.codec, cfg.codec),
        "video.pix_fmt": cfg.pix_fmt,
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": False,
        "video.g": cfg.gop,
        "video.crf": cfg.crf,
        "video.preset": None,
        "video.fast_decode": 0,
        "video.video_backend": "pyav",
        "video.extra_options": {},
        "is_depth_map": False,
    }


def static_info(
    features: Mapping[str, Feature],
    cfg: VideoConfig,
    fps: int,
    robot_type: str | None,
    chunks_size: int,
) -> dict[str, Any]:
    """The part of ``info.json`` fixed at creation (``meta/assistron.json`` pins its digest)."""
    feats: dict[str, Any] = {}
    for k, ft in features.items():
        d = ft.to_json()
        if ft.dtype == "video":
            d["info"] = video_info(ft, cfg, fps)
        feats[k] = d
    has_video = any(ft.dtype == "video" for ft in features.values())
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "chunks_size": chunks_size,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if has_video else None,
        "features": feats,
    }


def info_json(static: Mapping[str, Any], episodes: int, frames: int, tasks: int) -> dict:
    """``info.json``: ``static`` and the totals, keys in upstream's order."""
    dynamic = {
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "splits": {"train": f"0:{episodes}"} if episodes else {},
    }
    order = ("codebase_version", "robot_type", *DYNAMIC_INFO_KEYS[:3], "chunks_size")
    info = {k: (dynamic | static)[k] for k in order}
    info.update({k: v for k, v in (dynamic | static).items() if k not in info})
    return info


def marker_json(first_verified: int, video: VideoConfig, static: Mapping[str, Any]) -> dict:
    """``meta/assistron.json``: this layout, the video settings, the digest of ``info.json``'s
    fixed part and the first episode whose row carries digests; self-hashed."""
    body = {
        "layout_version": LAYOUT_VERSION,
        "writer": "assistron.recording.EpisodeWriter",
        "files_per_episode": 1,
        "file_index": "chunk_index = episode // chunks_size, "
        "file_index = episode % chunks_size; one episode per data/video/meta file",
        "first_verified_episode": first_verified,
        "video": video.stored(),
        "info_sha256": _sha256(_canonical(static)),
    }
    return {**body, "sha256": _sha256(_canonical(body))}


@dataclass(frozen=True)
class PendingEpisode:
    """The episode ``save_episode`` is committing: its index, first frame (dataset-wide),
    length, file location (``chunk_index``/``file_index``), task and extras (JSON)."""

    index: int
    start: int
    length: int
    loc: dict[str, int]
    task: str
    task_index: int
    extras_json: str

    @property
    def stop(self) -> int:
        return self.start + self.length


def episode_row(
    ep: PendingEpisode,
    video_keys: list[str],
    fps: int,
    ep_stats: Mapping[str, Mapping[str, np.ndarray]],
    histograms: Mapping[str, np.ndarray],
    *,
    data_sha: str,
    video_sha: Mapping[str, str],
    stats_sha: str,
) -> dict[str, Any]:
    """The episode's ``meta/episodes`` row (upstream's columns, then ours), its own digest
    last: the SHA-256 of the data file, of each video (by key) and of the ``stats.json``
    written with it."""
    loc = ep.loc
    row: dict[str, Any] = {
        "episode_index": ep.index,
        "tasks": [ep.task],
        "length": ep.length,
        "task_index": ep.task_index,
        "data/chunk_index": loc["chunk_index"],
        "data/file_index": loc["file_index"],
        "dataset_from_index": ep.start,
        "dataset_to_index": ep.stop,
    }
    for k in video_keys:
        row[f"videos/{k}/chunk_index"] = loc["chunk_index"]
        row[f"videos/{k}/file_index"] = loc["file_index"]
        row[f"videos/{k}/from_timestamp"] = 0.0
        row[f"videos/{k}/to_timestamp"] = ep.length / fps
    row["meta/episodes/chunk_index"] = loc["chunk_index"]
    row["meta/episodes/file_index"] = loc["file_index"]
    for k, st in ep_stats.items():
        for s, v in st.items():
            row[f"stats/{k}/{s}"] = _row_stat(s, v)
    for k, h in histograms.items():
        row[_HIST_PREFIX + k] = h.ravel().tolist()
    row["extras"] = ep.extras_json
    row[DATA_SHA] = data_sha
    for k, sha in video_sha.items():
        row[video_sha_key(k)] = sha
    row[STATS_SHA] = stats_sha
    row[ROW_SHA] = _row_digest(row)
    return row
