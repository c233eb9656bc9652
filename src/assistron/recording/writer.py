"""Writing a recording: :class:`EpisodeWriter` records episodes frame by frame and commits each
one crash-safely (the order of the moves is in the package docstring); a reopened writer
appends, after deleting what a killed recorder left and repairing the metadata."""

from __future__ import annotations

import fcntl
import json
import logging
import os
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from assistron.errors import ConfigError
from assistron.recording.integrity import (
    _parse_features,
    _read_episode_rows,
    _read_info,
    _read_marker,
    _read_tasks,
    _static_info,
    _tasks_from_rows,
)
from assistron.recording.layout import (
    PendingEpisode,
    _atomic_write_parquet,
    _tasks_table,
    _write_parquet,
    data_table,
    episode_row,
    info_json,
    marker_json,
    static_info,
)
from assistron.recording.reader import _load_columns
from assistron.recording.schema import (
    _NUMERIC,
    CHUNKS_SIZE,
    DATA_PATH,
    EPISODES_PATH,
    INDEX_KEYS,
    INFO_PATH,
    LOCK_PATH,
    MARKER_PATH,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_PATH,
    EpisodeInfo,
    Feature,
    RecordingError,
    VideoConfig,
    _chunk_file,
    _EpisodeCounts,
    _index_features,
    _json_bytes,
    _sha256,
    _strip,
    _validate,
    default_features,
)
from assistron.recording.stats import _histogram_stats, _numeric_stats, dataset_stats_bytes
from assistron.recording.video import _VideoEncoder
from assistron.util.files import atomic_write_bytes, fsync_path, tmp_name

logger = logging.getLogger(__name__)


class EpisodeWriter(_EpisodeCounts):
    """Record episodes frame by frame into a LeRobotDataset v3 style directory.

    Reopening an existing dataset appends (numbering continues); ``fps`` and ``features`` must
    then match what is stored (``features=None`` takes the stored ones), and the stored video
    settings are kept (``video`` must then agree on codec, pixel format, CRF and GOP).
    """

    def __init__(
        self,
        root: str | Path,
        fps: int = 15,
        features: Mapping[str, Feature] | None = None,
        video_keys: Iterable[str] | None = None,
        robot_type: str | None = "franka",
        video: VideoConfig | None = None,
    ) -> None:
        self.root = Path(root)
        (self.root / "meta").mkdir(parents=True, exist_ok=True)
        self._lock_fh = open(self.root / LOCK_PATH, "a+")  # held until close()
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_fh.close()
            raise RuntimeError(f"{self.root} is already open by another EpisodeWriter") from None
        self._closed = False
        try:
            self._open(fps, features, video_keys, robot_type, video)
        except BaseException:
            fcntl.flock(self._lock_fh, fcntl.LOCK_UN)
            self._lock_fh.close()
            self._closed = True
            raise

    # --------------------------------------------------------------------------- opening
    def _open(self, fps, features, video_keys, robot_type, video) -> None:
        feats = _requested_features(features, video_keys)
        self._stored_info: dict[str, Any] | None = None
        marker = None
        if (self.root / INFO_PATH).exists():
            feats, video, marker = self._reopen(fps, feats, video)
        else:
            feats = feats if feats is not None else default_features()
            self.robot_type = robot_type
            self.chunks_size = CHUNKS_SIZE
        self.video_config = video or VideoConfig()
        for k in feats:
            if k in INDEX_KEYS:
                raise ValueError(f"feature key {k!r} is reserved")
        self.fps = int(fps)
        self.features: dict[str, Feature] = feats
        self.video_keys = [k for k, f in feats.items() if f.dtype == "video"]
        if video_keys is not None and set(video_keys) != set(self.video_keys):
            raise ValueError(f"video_keys {sorted(video_keys)} != video features {self.video_keys}")
        self._cleanup_temp_files()
        self._load_committed(marker)
        self._buffer: dict[str, _Column | list[str]] = {}
        self._encoders: dict[str, _VideoEncoder] = {}
        self._num_frames = 0
        self._repair(marker)

    def _reopen(
        self, fps: int, feats: dict[str, Feature] | None, video: VideoConfig | None
    ) -> tuple[dict[str, Feature], VideoConfig | None, dict[str, Any] | None]:
        """The stored features, video settings and marker of the dataset at ``root`` (checked
        against what the caller asked for); sets the stored robot type and chunk size."""
        info = _read_info(self.root)
        marker = _read_marker(self.root, info)
        stored = {k: v for k, v in _parse_features(info, self.root).items() if k not in INDEX_KEYS}
        if int(info["fps"]) != fps:
            raise ConfigError(
                f"fps {fps} != stored fps {info['fps']} in {self.root}: record at "
                f"{info['fps']} fps or into a new folder"
            )
        if feats is not None and _strip(feats) != _strip(stored):
            raise ConfigError(
                f"features differ from those stored in {self.root}: pass features=None (the "
                "stored ones) or record into a new folder"
            )
        self.robot_type = info.get("robot_type")
        self.chunks_size = int(info.get("chunks_size", CHUNKS_SIZE))
        if marker is not None:
            self._stored_info = _static_info(info)
            kept = VideoConfig(**marker["video"])
            if video is not None and video.stored() != kept.stored():
                raise ConfigError(
                    f"video settings {video.stored()} differ from those stored in "
                    f"{self.root / MARKER_PATH} ({kept.stored()}); pass video=None"
                )
            video = video or kept
        elif video is None and isinstance(info.get("assistron"), dict):  # layout 1
            old = info["assistron"]
            video = VideoConfig(
                codec=old.get("video_codec", "libx264"),
                crf=int(old.get("video_crf", 23)),
                gop=int(old.get("video_gop", 15)),
            )
        return stored, video, marker

    def _load_committed(self, marker: Mapping[str, Any] | None) -> None:
        """The committed episodes, their tasks, numeric columns and image histograms (the
        stats of every later save are exact over all of them)."""
        self._committed = _read_episode_rows(self.root, self.features, marker)
        for ep in self._committed:
            if any("histogram" not in ep.stats.get(k, {}) for k in self.video_keys):
                raise RecordingError(
                    f"{self.root} was not written by EpisodeWriter (episode {ep.index} has no "
                    "exact image histograms): append with lerobot's LeRobotDataset.resume, or "
                    "record into a new root"
                )
        self._remove_orphans()
        tasks = _tasks_from_rows(self.root, self._committed)
        self.tasks = tasks if tasks is not None else _read_tasks(self.root)
        self._history: dict[str, list[np.ndarray]] = {k: [] for k in self._numeric_keys()}
        self._hist: dict[str, np.ndarray] = {
            k: np.zeros((3, 256), np.int64) for k in self.video_keys
        }
        for ep in self._committed:
            cols = _load_columns(self.root, ep, self._all_features, list(self._history), self.fps)
            for k in self._history:
                self._history[k].append(cols[k])
            for k in self.video_keys:
                self._hist[k] += ep.stats[k]["histogram"]

    def _repair(self, marker: Mapping[str, Any] | None) -> None:
        """Create or repair the metadata (a crash may have left info/stats one episode
        behind, or an unreferenced task in tasks.parquet)."""
        self._write_info()
        if marker is None:
            self._write_marker(first_verified=len(self._committed))
        if self._committed:
            atomic_write_bytes(self.root / STATS_PATH, self._stats_bytes(self._history, self._hist))
        if self._read_tasks_quietly() != self.tasks:
            if self.tasks:
                _atomic_write_parquet(self.root / TASKS_PATH, _tasks_table(self.tasks))
            else:
                (self.root / TASKS_PATH).unlink(missing_ok=True)

    # --------------------------------------------------------------------------- properties
    @property
    def _all_features(self) -> dict[str, Feature]:
        return {**self.features, **_index_features()}

    def _numeric_keys(self) -> list[str]:
        return [k for k, f in self._all_features.items() if f.dtype in _NUMERIC]

    @property
    def total_frames(self) -> int:
        """Committed frames."""
        return self._committed_frames()

    @property
    def num_buffered_frames(self) -> int:
        """Frames added to the episode in progress."""
        return self._num_frames

    # --------------------------------------------------------------------------- recording
    def add_frame(self, frame: Mapping[str, Any]) -> None:
        """Validate and append one frame; ValueError names the offending key."""
        self._check_open()
        unknown = [k for k in frame if k not in self.features]
        if unknown:
            raise ValueError(f"unknown feature key(s) {unknown}; declare them in features")
        values: dict[str, Any] = {}
        for key, ft in self.features.items():
            if key in frame:
                values[key] = _validate(key, ft, frame[key])
            elif ft.default is not None:
                values[key] = _validate(key, ft, ft.default)
            else:
                raise ValueError(f"frame is missing feature {key!r}")
        if self._num_frames == 0:
            self._start_episode()
        for k, v in values.items():
            if k in self._encoders:
                self._encoders[k].add(v)
            else:
                self._buffer[k].append(v)
        self._num_frames += 1

    def _start_episode(self) -> None:
        """Empty column buffers and one encoder a camera (temp names) for a new episode."""
        self._buffer = {
            k: [] if f.dtype == "string" else _Column(f.dtype)
            for k, f in self.features.items()
            if k not in self.video_keys
        }
        loc = _chunk_file(len(self._committed), self.chunks_size)
        for k in self.video_keys:
            path = self.root / VIDEO_PATH.format(video_key=k, **loc)
            self._encoders[k] = _VideoEncoder(
                tmp_name(path), self.fps, self.features[k].shape, self.video_config
            )

    def discard_episode(self) -> None:
        """Drop the episode in progress (deletes its temp files)."""
        for enc in self._encoders.values():
            enc.abort()
        self._encoders = {}
        self._buffer = {}
        self._num_frames = 0

    def save_episode(self, task: str, extras: Mapping[str, Any] | None = None) -> int:
        """Commit the buffered frames as one episode with prompt ``task``; returns its index."""
        self._check_open()
        if self._num_frames == 0:
            raise ValueError("save_episode: no frames were added")
        if not isinstance(task, str) or not task:
            raise ValueError("task must be a non-empty string")
        try:
            extras_json = json.dumps(dict(extras or {}), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"extras must be a JSON object: {exc}") from exc
        index = len(self._committed)
        new_task = task not in self.tasks
        ep = PendingEpisode(
            index=index,
            start=self.total_frames,
            length=self._num_frames,
            loc=_chunk_file(index, self.chunks_size),
            task=task,
            task_index=self.tasks.index(task) if not new_task else len(self.tasks),
            extras_json=extras_json,
        )
        # 1. finish videos (temp names), write the data table
        video_sha = {k: enc.finish() for k, enc in self._encoders.items()}
        cols = self._episode_columns(ep)
        data_path = self.root / DATA_PATH.format(**ep.loc)
        data_sha = _write_parquet(data_path, data_table(self._all_features, cols))
        # 2. episode stats, the dataset's new stats.json, the episode row (with digests)
        ep_stats = self._episode_stats(cols, ep.length)
        history = {k: [*v, cols[k]] for k, v in self._history.items()}
        hist = {k: h + self._encoders[k].hist for k, h in self._hist.items()}
        stats_bytes = self._stats_bytes(history, hist, ep.stop)
        stats_sha = _sha256(stats_bytes)
        histograms = {k: enc.hist for k, enc in self._encoders.items()}
        row = episode_row(
            ep,
            self.video_keys,
            self.fps,
            ep_stats,
            histograms,
            data_sha=data_sha,
            video_sha=video_sha,
            stats_sha=stats_sha,
        )
        ep_path = self.root / EPISODES_PATH.format(**ep.loc)
        _write_parquet(ep_path, pa.Table.from_pylist([row]))
        # 3. commit: files in place, episode row last; then tasks, info and stats
        self._commit(data_path, ep_path, task if new_task else None)
        self._history, self._hist = history, hist
        self._committed.append(self._committed_info(ep, ep_stats, data_sha, video_sha, stats_sha))
        self._encoders = {}
        self._buffer = {}
        self._num_frames = 0
        self._write_info()
        atomic_write_bytes(self.root / STATS_PATH, stats_bytes)
        return ep.index

    def _episode_columns(self, ep: PendingEpisode) -> dict[str, np.ndarray]:
        """The buffered columns and the index columns of episode ``ep``."""
        n, start = ep.length, ep.start
        cols: dict[str, np.ndarray] = {}
        for k in self._buffer:
            buf = self._buffer[k]
            cols[k] = buf.array() if isinstance(buf, _Column) else np.asarray(buf, dtype=object)
        cols["timestamp"] = (np.arange(n) / self.fps).astype(np.float32)
        cols["frame_index"] = np.arange(n, dtype=np.int64)
        cols["episode_index"] = np.full(n, ep.index, dtype=np.int64)
        cols["index"] = np.arange(start, start + n, dtype=np.int64)
        cols["task_index"] = np.full(n, ep.task_index, dtype=np.int64)
        return cols

    def _episode_stats(
        self, cols: Mapping[str, np.ndarray], n: int
    ) -> dict[str, dict[str, np.ndarray]]:
        ep_stats: dict[str, dict[str, np.ndarray]] = {}
        for k in self._numeric_keys():
            ep_stats[k] = _numeric_stats(cols[k].reshape(n, -1))
        for k, enc in self._encoders.items():
            ep_stats[k] = _histogram_stats(enc.hist, n)
        return ep_stats

    def _commit(self, data_path: Path, ep_path: Path, new_task: str | None) -> None:
        """Move the episode's files in place, its episode row last (the commit marker);
        ``new_task`` is added to ``tasks.parquet`` first."""
        if new_task is not None:
            _atomic_write_parquet(self.root / TASKS_PATH, _tasks_table([*self.tasks, new_task]))
        os.replace(tmp_name(data_path), data_path)
        for enc in self._encoders.values():
            final = enc.path.with_name(enc.path.name.rsplit(".tmp-", 1)[0])
            os.replace(enc.path, final)
        os.replace(tmp_name(ep_path), ep_path)
        dirs = {data_path.parent, ep_path.parent, *(e.path.parent for e in self._encoders.values())}
        for d in dirs:
            fsync_path(d)
        if new_task is not None:
            self.tasks.append(new_task)

    def _committed_info(
        self,
        ep: PendingEpisode,
        ep_stats: dict[str, dict[str, np.ndarray]],
        data_sha: str,
        video_sha: dict[str, str],
        stats_sha: str,
    ) -> EpisodeInfo:
        """What the reader would parse from the row just committed."""
        n = ep.length
        return EpisodeInfo(
            index=ep.index,
            task=ep.task,
            task_index=ep.task_index,
            length=n,
            from_index=ep.start,
            to_index=ep.stop,
            data_path=DATA_PATH.format(**ep.loc),
            video_paths={k: VIDEO_PATH.format(video_key=k, **ep.loc) for k in self.video_keys},
            extras=json.loads(ep.extras_json),
            stats=ep_stats,
            sha256={"data": data_sha, **video_sha},
            video_window={k: (0.0, n / self.fps) for k in self.video_keys},
            stats_sha256=stats_sha,
        )

    def close(self) -> None:
        """Release the dataset; an unsaved episode in progress is discarded with a warning."""
        if self._closed:
            return
        if self._num_frames:
            warnings.warn(
                f"EpisodeWriter.close(): discarding {self._num_frames} unsaved frames",
                stacklevel=2,
            )
        self.discard_episode()
        fcntl.flock(self._lock_fh, fcntl.LOCK_UN)
        self._lock_fh.close()
        self._closed = True

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --------------------------------------------------------------------------- internals
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("EpisodeWriter is closed")

    def _write_info(self) -> None:
        if self._stored_info is not None:  # fixed at creation; verified against the marker
            static = dict(self._stored_info)
        else:
            static = static_info(
                self._all_features, self.video_config, self.fps, self.robot_type, self.chunks_size
            )
        info = info_json(static, len(self._committed), self.total_frames, len(self.tasks))
        atomic_write_bytes(self.root / INFO_PATH, _json_bytes(info))
        self._stored_info = _static_info(info)

    def _write_marker(self, first_verified: int) -> None:
        assert self._stored_info is not None, "write info.json first"
        marker = marker_json(first_verified, self.video_config, self._stored_info)
        atomic_write_bytes(self.root / MARKER_PATH, _json_bytes(marker))

    def _stats_bytes(
        self,
        history: Mapping[str, list[np.ndarray]],
        hist: Mapping[str, np.ndarray],
        total: int | None = None,
    ) -> bytes:
        total = self.total_frames if total is None else total
        return dataset_stats_bytes(self._all_features, history, hist, total)

    def _read_tasks_quietly(self) -> list[str] | None:
        try:
            return _read_tasks(self.root)
        except RecordingError:
            return None

    def _remove_orphans(self) -> None:
        """Delete files of episodes that were never committed (a crash inside save_episode)."""
        n = len(self._committed)
        keep = {self.root / e.data_path for e in self._committed}
        for e in self._committed:
            keep.update(self.root / p for p in e.video_paths.values())
        pats = [(self.root / "data").glob("chunk-*/file-*.parquet")]
        pats += [(self.root / "videos").glob("*/chunk-*/file-*.mp4")]
        for group in pats:
            for p in group:
                try:
                    ep = int(p.parent.name[6:]) * self.chunks_size + int(p.stem[5:])
                except ValueError:
                    continue
                if p not in keep and ep >= n:
                    logger.info("removing %s: left by a recorder stopped while saving", p)
                    p.unlink(missing_ok=True)

    def _cleanup_temp_files(self) -> None:
        for sub in ("meta", "data", "videos"):
            for p in (self.root / sub).rglob("*.tmp-*"):
                if p.is_file():
                    p.unlink(missing_ok=True)


def _requested_features(
    features: Mapping[str, Feature] | None, video_keys: Iterable[str] | None
) -> dict[str, Feature] | None:
    """The caller's features with ``video_keys``' image features stored as video."""
    feats = dict(features) if features is not None else None
    if feats is not None and video_keys is not None:
        for k in video_keys:
            if k not in feats or feats[k].dtype not in ("video", "image"):
                raise ValueError(f"video key {k!r} is not an image/video feature")
            f = feats[k]
            feats[k] = Feature("video", f.shape, f.names or ["height", "width", "channels"])
    for k, f in (feats or {}).items():
        if f.dtype == "image":
            raise ValueError(f"image feature {k!r} must be stored as video (video_keys)")
    return feats


class _Column:
    """A numeric column of the episode in progress, in one growing array (capacity doubles):
    a few bytes per frame, where a list of small arrays costs ~100 bytes of overhead each (an
    hour-long ``assistron run`` records 54 000 frames)."""

    def __init__(self, dtype: str) -> None:
        self.dtype = dtype
        self._data: np.ndarray | None = None
        self._n = 0

    def append(self, value: np.ndarray) -> None:
        if self._data is None:  # the shape of what _validate returns (a category: a scalar)
            self._data = np.empty((64, *np.shape(value)), dtype=self.dtype)
        if self._n == len(self._data):
            grown = np.empty((2 * len(self._data), *self._data.shape[1:]), self._data.dtype)
            grown[: self._n] = self._data
            self._data = grown
        self._data[self._n] = value
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def array(self) -> np.ndarray:
        assert self._data is not None, "no frames"
        return self._data[: self._n].copy()
