"""Episode recording in a LeRobotDataset v3 compatible layout (pyarrow + PyAV, no ``lerobot``).

``lerobot`` >= 0.5 needs Python 3.12; ``lerobot`` 0.4.x and the standalone ``lerobot-dataset``
0.4.4 install on 3.11 but pin ``av<16`` (lerobot also ``torch<2.11``), so this module writes and
reads the v3 layout itself. The standalone ``LeRobotDataset`` 0.4.4 reads what it writes.

Layout under ``root`` (``E`` = episode index, ``c = E // chunks_size``, ``f = E % chunks_size``,
formatted ``{:03d}`` exactly as upstream's templates)::

    meta/info.json                     codebase_version "v3.0", fps, features, totals, templates
    meta/stats.json                    per-feature mean/std/min/max/count/q01/q10/q50/q90/q99
    meta/tasks.parquet                 task (pandas index) -> task_index
    meta/episodes/chunk-c/file-f.parquet   one row: episode E's index/length/offsets/stats/extras
    data/chunk-c/file-f.parquet        episode E's frames (non-video features + index columns)
    videos/<video_key>/chunk-c/file-f.mp4  episode E's frames of one camera (H.264, yuv420p)

Deviations from upstream v3 (also recorded under ``info["assistron"]``):

* One episode per data / video / episode-metadata file: upstream packs several episodes into a
  file until ``data_files_size_in_mb`` / ``video_files_size_in_mb``. The path templates and
  chunk/file columns are upstream's, so an upstream reader resolves the same files; every
  ``videos/<key>/from_timestamp`` is 0.
* Default codec is libx264 (upstream: libsvtav1), GOP 15 frames (upstream: 2), CRF 23.
* ``control_mode`` is an int64 code; its labels are in the feature's ``categories`` (extra key).
* Per-episode ``extras`` (any JSON object) are a JSON string column ``extras`` of the episode
  row, which also has ``task_index`` and, for exact image stats, ``assistron/histogram/<key>``
  (3 x 256 counts); its ``stats/<key>/<stat>`` columns are flattened float lists.
* Stats of numeric features are exact over the whole dataset (upstream averages per-episode
  quantiles); image stats come from exact per-channel 256-bin histograms of every frame (upstream
  samples frames). Image stats are scaled to [0, 1] with shape (3, 1, 1) as upstream. The
  writer keeps all numeric columns in memory and recomputes stats.json at each save
  (O(total frames); fine for sim-scale datasets).
* Only scalar (shape ``(1,)``) and vector features besides videos; no "image" (PNG) features.

Crash safety: frames are encoded to ``*.tmp-<pid>`` files while recording. ``save_episode`` closes
them and writes the data and episode-row files under temp names (fsynced), replaces
``tasks.parquet`` if the task is new, then moves each file in place with ``os.replace``; the
episode's ``meta/episodes`` file is moved last and is the commit marker. ``info.json`` and
``stats.json`` are then replaced atomically. Readers list only committed episode files, so a
recorder killed at any point leaves every completed episode readable; a reopened writer deletes
stale temp files, overwrites orphans and repairs ``info.json``. One writer per dataset (flock).
"""

from __future__ import annotations

import fcntl
import json
import os
import warnings
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

CODEBASE_VERSION = "v3.0"
LAYOUT_VERSION = 1
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
LOCK_PATH = "meta/.writer.lock"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
CONTROL_MODES = ("AUTO", "ASSIST", "VOICE", "STOP", "EXPERT")
EXTERIOR_KEY = "observation.images.exterior"
WRIST_KEY = "observation.images.wrist"
INDEX_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
_HIST_PREFIX = "assistron/histogram/"
_CODEC_NAMES = {"libx264": "h264", "libx265": "hevc", "libsvtav1": "av1", "libaom-av1": "av1"}
_NUMERIC = {"float32", "float64", "int32", "int64", "bool"}
_ARROW = {
    "float32": pa.float32(),
    "float64": pa.float64(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "bool": pa.bool_(),
    "string": pa.string(),
}


def _tmp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}.tmp-{os.getpid()}")


@dataclass(frozen=True)
class Feature:
    """One per-frame feature: dtype ("video", "float32", "float64", "int32", "int64", "bool",
    "string"; "image" = a (H, W, 3) uint8 camera that ``video_keys`` turns into "video"), shape,
    optional per-dim names, optional categories (int code labels) and an optional default used
    when a frame omits the key."""

    dtype: str
    shape: tuple[int, ...]
    names: list[str] | None = None
    categories: tuple[str, ...] | None = None
    default: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        if self.dtype in ("video", "image"):
            if len(self.shape) != 3 or self.shape[2] != 3:
                raise ValueError(f"video feature needs shape (H, W, 3), got {self.shape}")
            if self.shape[0] % 2 or self.shape[1] % 2:
                raise ValueError(f"video height/width must be even (yuv420p), got {self.shape}")
        elif self.dtype == "string":
            if self.shape != (1,):
                raise ValueError("string features must have shape (1,)")
        elif self.dtype in _NUMERIC:
            if len(self.shape) != 1 or self.shape[0] < 1:
                raise ValueError(f"numeric features must be 1-D, got shape {self.shape}")
        else:
            raise ValueError(f"unsupported dtype {self.dtype!r}")
        if self.categories is not None:
            if self.dtype != "int64" or self.shape != (1,):
                raise ValueError("categorical features must be int64 with shape (1,)")
            object.__setattr__(self, "categories", tuple(self.categories))

    def to_json(self) -> dict[str, Any]:
        """Upstream feature dict (plus ``categories`` / ``default`` when set)."""
        out: dict[str, Any] = {"dtype": self.dtype, "shape": list(self.shape), "names": self.names}
        if self.categories is not None:
            out["categories"] = list(self.categories)
        if self.default is not None:
            out["default"] = self.default
        return out

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Feature:
        """Inverse of :meth:`to_json` (ignores upstream's ``info`` block)."""
        cats = d.get("categories")
        return cls(
            dtype=d["dtype"],
            shape=tuple(d["shape"]),
            names=d.get("names"),
            categories=tuple(cats) if cats is not None else None,
            default=d.get("default"),
        )


@dataclass(frozen=True)
class VideoConfig:
    """Encoder settings for video features (PyAV's bundled ffmpeg)."""

    codec: str = "libx264"
    pix_fmt: str = "yuv420p"
    crf: int = 23
    gop: int = 15
    threads: int = 0  # 0 = encoder default (auto)


JOINT_NAMES = [f"joint_{i}" for i in range(1, 8)]


def default_features(
    image_shape: tuple[int, int, int] = (224, 224, 3),
    extras: Mapping[str, Feature] | None = None,
) -> dict[str, Feature]:
    """Assistron's episode features (DROID-style): two cameras, state, action, gripper, mode.

    ``extras`` adds features such as ``{"p_it": Feature("float32", (1,)),
    "phase": Feature("string", (1,), default="")}``.
    """
    img_names = ["height", "width", "channels"]
    feats = {
        EXTERIOR_KEY: Feature("video", image_shape, img_names),
        WRIST_KEY: Feature("video", image_shape, img_names),
        "observation.state": Feature("float32", (8,), [*JOINT_NAMES, "gripper"]),
        "action": Feature(
            "float32", (8,), [f"{j}_velocity" for j in JOINT_NAMES] + ["gripper_position"]
        ),
        "gripper_state": Feature("float32", (1,), ["gripper"]),
        "control_mode": Feature("int64", (1,), None, categories=CONTROL_MODES),
    }
    if extras:
        feats.update(extras)
    return feats


def _index_features() -> dict[str, Feature]:
    return {
        "timestamp": Feature("float32", (1,)),
        "frame_index": Feature("int64", (1,)),
        "episode_index": Feature("int64", (1,)),
        "index": Feature("int64", (1,)),
        "task_index": Feature("int64", (1,)),
    }


def _arrow_type(ft: Feature) -> pa.DataType:
    base = _ARROW[ft.dtype]
    return base if ft.shape == (1,) else pa.list_(base, ft.shape[0])


def _chunk_file(ep: int, chunks_size: int) -> dict[str, int]:
    return {"chunk_index": ep // chunks_size, "file_index": ep % chunks_size}


def _fsync_write(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    """Make renames in ``path`` durable (power loss); SIGKILL safety does not need it."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    _fsync_write(tmp, data)
    os.replace(tmp, path)


def _atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, json.dumps(obj, indent=4, ensure_ascii=False).encode())


def _write_parquet(path: Path, table: pa.Table) -> None:
    """Write ``table`` to ``path``'s temp name, fsync; caller does the ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    pq.write_table(table, tmp, compression="snappy")
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())


def _atomic_write_parquet(path: Path, table: pa.Table) -> None:
    _write_parquet(path, table)
    os.replace(_tmp_name(path), path)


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


# ----------------------------------------------------------------------------------- stats


def _numeric_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """mean/std/min/max/count/quantiles over axis 0 of a (T, D) array."""
    x = x.astype(np.float64)
    out = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([x.shape[0]]),
    }
    qs = np.quantile(x, QUANTILES, axis=0)
    for q, v in zip(QUANTILES, qs, strict=True):
        out[f"q{round(q * 100):02d}"] = v
    return out


def _histogram_stats(hist: np.ndarray, num_frames: int) -> dict[str, np.ndarray]:
    """Per-channel stats from a (3, 256) pixel histogram, scaled to [0, 1], shape (3, 1, 1)."""
    hist = hist.astype(np.float64)
    values = np.arange(256, dtype=np.float64)
    n = hist.sum(axis=1)
    mean = (hist * values).sum(axis=1) / n
    var = (hist * (values - mean[:, None]) ** 2).sum(axis=1) / n
    cdf = np.cumsum(hist, axis=1)
    nz = hist > 0
    out = {
        "min": nz.argmax(axis=1).astype(np.float64),
        "max": 255.0 - nz[:, ::-1].argmax(axis=1),
        "mean": mean,
        "std": np.sqrt(var),
    }
    for q in QUANTILES:  # inverted CDF: smallest value with cdf >= q * n
        out[f"q{round(q * 100):02d}"] = (cdf >= (q * n)[:, None]).argmax(axis=1).astype(float)
    res = {k: (v / 255.0).reshape(3, 1, 1) for k, v in out.items()}
    res["count"] = np.array([num_frames])
    return res


def _jsonable(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
    return {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in stats.items()}


# ----------------------------------------------------------------------------------- video


class _VideoEncoder:
    """Streams RGB uint8 frames into one mp4 file."""

    def __init__(self, path: Path, fps: int, shape: tuple[int, ...], cfg: VideoConfig) -> None:
        self.path = path
        self.fps = fps
        self.n = 0
        self.hist = np.zeros((3, 256), dtype=np.int64)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), mode="w", format="mp4")
        stream = self.container.add_stream(cfg.codec, rate=fps)
        stream.width, stream.height = shape[1], shape[0]
        stream.pix_fmt = cfg.pix_fmt
        opts = {"g": str(cfg.gop)}
        if cfg.codec in ("libx264", "libx265", "libsvtav1"):
            opts["crf"] = str(cfg.crf)
        stream.options = opts
        if cfg.threads:
            stream.codec_context.thread_count = cfg.threads
        self.stream = stream

    def add(self, img: np.ndarray) -> None:
        frame = av.VideoFrame.from_ndarray(img, format="rgb24")
        frame.pts = self.n
        frame.time_base = Fraction(1, self.fps)
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.n += 1
        for c in range(3):
            self.hist[c] += np.bincount(img[..., c].ravel(), minlength=256)

    def finish(self) -> None:
        for packet in self.stream.encode(None):
            self.container.mux(packet)
        self.container.close()
        with open(self.path, "rb+") as fh:
            os.fsync(fh.fileno())

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # best effort clean-up of a half-written file
            pass
        self.path.unlink(missing_ok=True)


def _iter_video(path: Path) -> Iterator[np.ndarray]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            yield frame.to_ndarray(format="rgb24")


def decode_video(path: str | Path) -> np.ndarray:
    """Decode a whole video file to a (T, H, W, 3) uint8 array."""
    frames = list(_iter_video(Path(path)))
    if not frames:
        raise ValueError(f"no frames decoded from {path}")
    return np.stack(frames)


# ----------------------------------------------------------------------------------- metadata


@dataclass(frozen=True)
class EpisodeInfo:
    """Metadata of one committed episode."""

    index: int
    task: str
    task_index: int
    length: int
    from_index: int
    to_index: int
    data_path: str
    video_paths: dict[str, str]
    extras: dict[str, Any]
    stats: dict[str, dict[str, np.ndarray]] = field(default_factory=dict, repr=False)


def _read_info(root: Path) -> dict[str, Any]:
    with open(root / INFO_PATH, encoding="utf-8") as fh:
        info = json.load(fh)
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise ValueError(f"{root}: codebase_version {info.get('codebase_version')!r} != v3.0")
    return info


def _read_episode_rows(root: Path, features: Mapping[str, Feature]) -> list[EpisodeInfo]:
    """All committed episodes (their ``meta/episodes`` files), sorted by index."""
    eps: list[EpisodeInfo] = []
    video_keys = [k for k, f in features.items() if f.dtype == "video"]
    for path in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        for row in pq.read_table(path).to_pylist():
            stats: dict[str, dict[str, np.ndarray]] = {}
            for col, val in row.items():
                if col.startswith("stats/") and val is not None:
                    key, stat = col[len("stats/") :].rsplit("/", 1)
                    stats.setdefault(key, {})[stat] = np.asarray(val)
                elif col.startswith(_HIST_PREFIX):
                    key = col[len(_HIST_PREFIX) :]
                    stats.setdefault(key, {})["histogram"] = np.asarray(val).reshape(3, 256)
            eps.append(
                EpisodeInfo(
                    index=int(row["episode_index"]),
                    task=row["tasks"][0],
                    task_index=int(row["task_index"]),
                    length=int(row["length"]),
                    from_index=int(row["dataset_from_index"]),
                    to_index=int(row["dataset_to_index"]),
                    data_path=DATA_PATH.format(
                        chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
                    ),
                    video_paths={
                        k: VIDEO_PATH.format(
                            video_key=k,
                            chunk_index=row[f"videos/{k}/chunk_index"],
                            file_index=row[f"videos/{k}/file_index"],
                        )
                        for k in video_keys
                    },
                    extras=json.loads(row["extras"]) if row.get("extras") else {},
                    stats=stats,
                )
            )
    eps.sort(key=lambda e: e.index)
    for i, ep in enumerate(eps):
        if ep.index != i:
            raise ValueError(f"{root}: episode indices are not contiguous at {i} ({ep.index})")
    return eps


def _read_tasks(root: Path) -> list[str]:
    path = root / TASKS_PATH
    if not path.exists():
        return []
    table = pq.read_table(path)
    order = np.argsort(table.column("task_index").to_numpy())
    tasks = table.column("task").to_pylist()
    return [tasks[i] for i in order]


def _column_to_numpy(col: pa.ChunkedArray, ft: Feature) -> np.ndarray:
    if ft.dtype == "string":
        return np.asarray(col.to_pylist(), dtype=object)
    arr = col.combine_chunks()
    if ft.shape == (1,):
        return arr.to_numpy(zero_copy_only=False).astype(ft.dtype, copy=False)
    flat = arr.flatten().to_numpy(zero_copy_only=False).astype(ft.dtype, copy=False)
    return flat.reshape(len(arr), ft.shape[0])


# ----------------------------------------------------------------------------------- writer


class EpisodeWriter:
    """Record episodes frame by frame into a LeRobotDataset v3 style directory.

    Reopening an existing dataset appends (numbering continues); ``fps`` and ``features`` must
    then match what is stored (``features=None`` takes the stored ones).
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
        self.video_config = video or VideoConfig()
        (self.root / "meta").mkdir(parents=True, exist_ok=True)
        self._lock_fh = open(self.root / LOCK_PATH, "a+")  # held until close()
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_fh.close()
            raise RuntimeError(f"{self.root} is already open by another EpisodeWriter") from None
        self._closed = False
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
        if (self.root / INFO_PATH).exists():
            info = _read_info(self.root)
            stored = {
                k: Feature.from_json(v) for k, v in info["features"].items() if k not in INDEX_KEYS
            }
            if int(info["fps"]) != fps:
                raise ValueError(f"fps {fps} != stored fps {info['fps']} in {self.root}")
            if feats is not None and _strip(feats) != _strip(stored):
                raise ValueError(f"features differ from those stored in {self.root}")
            feats = stored
            self.robot_type = info.get("robot_type")
            self.chunks_size = int(info.get("chunks_size", CHUNKS_SIZE))
        else:
            feats = feats if feats is not None else default_features()
            self.robot_type = robot_type
            self.chunks_size = CHUNKS_SIZE
        for k in feats:
            if k in INDEX_KEYS:
                raise ValueError(f"feature key {k!r} is reserved")
        self.fps = int(fps)
        self.features: dict[str, Feature] = feats
        self.video_keys = [k for k, f in feats.items() if f.dtype == "video"]
        if video_keys is not None and set(video_keys) != set(self.video_keys):
            raise ValueError(f"video_keys {sorted(video_keys)} != video features {self.video_keys}")
        self._cleanup_temp_files()
        self.tasks = _read_tasks(self.root)
        self._episodes = _read_episode_rows(self.root, feats)
        self._history: dict[str, list[np.ndarray]] = {k: [] for k in self._numeric_keys()}
        self._hist: dict[str, np.ndarray] = {
            k: np.zeros((3, 256), np.int64) for k in self.video_keys
        }
        for ep in self._episodes:
            table = pq.read_table(self.root / ep.data_path, columns=list(self._history))
            for k in self._history:
                self._history[k].append(_column_to_numpy(table.column(k), self._all_features[k]))
            for k in self.video_keys:
                self._hist[k] += ep.stats[k]["histogram"]
        self._buffer: dict[str, list[Any]] = {}
        self._encoders: dict[str, _VideoEncoder] = {}
        self._num_frames = 0
        self._write_info()  # creates or repairs (a crash may have left it one episode behind)
        if self._episodes:
            self._write_stats()

    # --------------------------------------------------------------------------- properties
    @property
    def _all_features(self) -> dict[str, Feature]:
        return {**self.features, **_index_features()}

    def _numeric_keys(self) -> list[str]:
        return [k for k, f in self._all_features.items() if f.dtype in _NUMERIC]

    @property
    def num_episodes(self) -> int:
        """Committed episodes."""
        return len(self._episodes)

    @property
    def total_frames(self) -> int:
        """Committed frames."""
        return self._episodes[-1].to_index if self._episodes else 0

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
            self._buffer = {k: [] for k in self.features if k not in self.video_keys}
            ep = len(self._episodes)
            for k in self.video_keys:
                path = self.root / VIDEO_PATH.format(
                    video_key=k, **_chunk_file(ep, self.chunks_size)
                )
                self._encoders[k] = _VideoEncoder(
                    _tmp_name(path), self.fps, self.features[k].shape, self.video_config
                )
        for k, v in values.items():
            if k in self._encoders:
                self._encoders[k].add(v)
            else:
                self._buffer[k].append(v)
        self._num_frames += 1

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
        ep = len(self._episodes)
        n = self._num_frames
        start = self.total_frames
        loc = _chunk_file(ep, self.chunks_size)
        new_task = task not in self.tasks
        task_index = self.tasks.index(task) if not new_task else len(self.tasks)

        # 1. finish videos (temp names), build the data table
        for enc in self._encoders.values():
            enc.finish()
        cols: dict[str, np.ndarray] = {}
        for k in self._buffer:
            ft = self.features[k]
            cols[k] = (
                np.asarray(self._buffer[k], dtype=object)
                if ft.dtype == "string"
                else np.stack(self._buffer[k])
            )
        cols["timestamp"] = (np.arange(n) / self.fps).astype(np.float32)
        cols["frame_index"] = np.arange(n, dtype=np.int64)
        cols["episode_index"] = np.full(n, ep, dtype=np.int64)
        cols["index"] = np.arange(start, start + n, dtype=np.int64)
        cols["task_index"] = np.full(n, task_index, dtype=np.int64)
        data_path = self.root / DATA_PATH.format(**loc)
        _write_parquet(data_path, self._data_table(cols))

        # 2. episode stats and metadata row
        ep_stats: dict[str, dict[str, np.ndarray]] = {}
        for k in self._numeric_keys():
            ep_stats[k] = _numeric_stats(cols[k].reshape(n, -1))
        for k, enc in self._encoders.items():
            ep_stats[k] = _histogram_stats(enc.hist, n)
        row: dict[str, Any] = {
            "episode_index": ep,
            "tasks": [task],
            "length": n,
            "task_index": task_index,
            "data/chunk_index": loc["chunk_index"],
            "data/file_index": loc["file_index"],
            "dataset_from_index": start,
            "dataset_to_index": start + n,
        }
        for k in self.video_keys:
            row[f"videos/{k}/chunk_index"] = loc["chunk_index"]
            row[f"videos/{k}/file_index"] = loc["file_index"]
            row[f"videos/{k}/from_timestamp"] = 0.0
            row[f"videos/{k}/to_timestamp"] = n / self.fps
        row["meta/episodes/chunk_index"] = loc["chunk_index"]
        row["meta/episodes/file_index"] = loc["file_index"]
        for k, st in ep_stats.items():
            for s, v in st.items():
                row[f"stats/{k}/{s}"] = np.asarray(v, dtype=np.float64).ravel().tolist()
        for k, enc in self._encoders.items():
            row[_HIST_PREFIX + k] = enc.hist.ravel().tolist()
        row["extras"] = extras_json
        ep_path = self.root / EPISODES_PATH.format(**loc)
        _write_parquet(ep_path, pa.Table.from_pylist([row]))

        # 3. commit: files in place, episode row last; then tasks, info and stats
        if new_task:
            _atomic_write_parquet(self.root / TASKS_PATH, _tasks_table([*self.tasks, task]))
        os.replace(_tmp_name(data_path), data_path)
        for enc in self._encoders.values():
            final = enc.path.with_name(enc.path.name.rsplit(".tmp-", 1)[0])
            os.replace(enc.path, final)
        os.replace(_tmp_name(ep_path), ep_path)
        dirs = {data_path.parent, ep_path.parent, *(e.path.parent for e in self._encoders.values())}
        for d in dirs:
            _fsync_dir(d)

        if new_task:
            self.tasks.append(task)
        for k in self._history:
            self._history[k].append(cols[k])
        for k, enc in self._encoders.items():
            self._hist[k] += enc.hist
        self._episodes.append(
            EpisodeInfo(
                index=ep,
                task=task,
                task_index=task_index,
                length=n,
                from_index=start,
                to_index=start + n,
                data_path=str(data_path.relative_to(self.root)),
                video_paths={k: VIDEO_PATH.format(video_key=k, **loc) for k in self.video_keys},
                extras=json.loads(extras_json),
                stats=ep_stats,
            )
        )
        self._encoders = {}
        self._buffer = {}
        self._num_frames = 0
        self._write_info()
        self._write_stats()
        return ep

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

    def _data_table(self, cols: Mapping[str, np.ndarray]) -> pa.Table:
        arrays, fields = [], []
        for k, ft in self._all_features.items():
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
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields))

    def _write_info(self) -> None:
        feats: dict[str, Any] = {}
        for k, ft in self._all_features.items():
            d = ft.to_json()
            if ft.dtype == "video":
                d["info"] = {
                    "video.height": ft.shape[0],
                    "video.width": ft.shape[1],
                    "video.codec": _CODEC_NAMES.get(
                        self.video_config.codec, self.video_config.codec
                    ),
                    "video.pix_fmt": self.video_config.pix_fmt,
                    "video.is_depth_map": False,
                    "video.fps": self.fps,
                    "video.channels": 3,
                    "has_audio": False,
                }
            feats[k] = d
        n = len(self._episodes)
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": n,
            "total_frames": self.total_frames,
            "total_tasks": len(self.tasks),
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": self.fps,
            "splits": {"train": f"0:{n}"} if n else {},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.video_keys else None,
            "features": feats,
            "assistron": {
                "layout_version": LAYOUT_VERSION,
                "files_per_episode": 1,
                "file_index": "chunk_index = episode // chunks_size, "
                "file_index = episode % chunks_size; one episode per data/video/meta file",
                "video_codec": self.video_config.codec,
                "video_crf": self.video_config.crf,
                "video_gop": self.video_config.gop,
            },
        }
        _atomic_write_json(self.root / INFO_PATH, info)

    def _write_stats(self) -> None:
        stats: dict[str, dict[str, np.ndarray]] = {}
        for k in self._all_features:
            if k in self._history:
                x = np.concatenate(self._history[k])
                stats[k] = _numeric_stats(x.reshape(len(x), -1))
            elif k in self._hist:
                stats[k] = _histogram_stats(self._hist[k], self.total_frames)
        _atomic_write_json(self.root / STATS_PATH, _jsonable(stats))

    def _cleanup_temp_files(self) -> None:
        for sub in ("meta", "data", "videos"):
            for p in (self.root / sub).rglob("*.tmp-*"):
                if p.is_file():
                    p.unlink(missing_ok=True)


def _strip(feats: Mapping[str, Feature]) -> dict[str, tuple[Any, ...]]:
    return {k: (f.dtype, f.shape, f.categories) for k, f in feats.items()}


def _validate(key: str, ft: Feature, value: Any) -> Any:
    """Convert ``value`` to the feature's storage type or raise ValueError naming ``key``."""
    if ft.dtype == "video":
        if not isinstance(value, np.ndarray) or value.dtype != np.uint8:
            got = getattr(value, "dtype", type(value).__name__)
            raise ValueError(f"{key!r}: expected uint8 image array, got {got}")
        if value.shape != ft.shape:
            raise ValueError(f"{key!r}: expected shape {ft.shape}, got {value.shape}")
        return np.ascontiguousarray(value)
    if ft.dtype == "string":
        if not isinstance(value, str):
            raise ValueError(f"{key!r}: expected str, got {type(value).__name__}")
        return str(value)
    if ft.categories is not None:
        if isinstance(value, str):
            if value not in ft.categories:
                raise ValueError(f"{key!r}: {value!r} not in {list(ft.categories)}")
            return np.int64(ft.categories.index(value))
        if hasattr(value, "name") and getattr(value, "name", None) in ft.categories:  # enums
            return np.int64(ft.categories.index(value.name))
    arr = np.asarray(value)
    if ft.shape == (1,) and arr.shape == ():
        arr = arr.reshape(1)
    if arr.shape != ft.shape:
        raise ValueError(f"{key!r}: expected shape {ft.shape}, got {arr.shape}")
    kinds = {"float32": "fiub", "float64": "fiub", "int32": "iub", "int64": "iub", "bool": "b"}
    if arr.dtype.kind not in kinds[ft.dtype]:
        raise ValueError(f"{key!r}: dtype {arr.dtype} cannot be stored as {ft.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = arr.astype(ft.dtype)
    if out.dtype.kind == "f" and not np.isfinite(out).all():
        raise ValueError(f"{key!r}: contains NaN or Inf (or overflows {ft.dtype})")
    if out.dtype.kind == "i" and not np.array_equal(out, arr):
        raise ValueError(f"{key!r}: values overflow {ft.dtype}")
    if ft.categories is not None and not 0 <= int(out[0]) < len(ft.categories):
        raise ValueError(f"{key!r}: code {int(out[0])} not in 0..{len(ft.categories) - 1}")
    return out[0] if ft.shape == (1,) else out


# ----------------------------------------------------------------------------------- reader


@dataclass
class Episode:
    """One loaded episode: ``frames[key]`` is (T,) for shape-(1,) features, else (T, *shape)."""

    index: int
    task: str
    fps: int
    frames: dict[str, np.ndarray]
    extras: dict[str, Any]

    def __len__(self) -> int:
        return len(self.frames["frame_index"])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.frames[key]


class EpisodeReader:
    """Read a dataset written by :class:`EpisodeWriter`; sees committed episodes only."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not (self.root / INFO_PATH).exists():
            raise FileNotFoundError(f"{self.root / INFO_PATH} not found")
        self.info = _read_info(self.root)
        self.fps = int(self.info["fps"])
        self.features = {k: Feature.from_json(v) for k, v in self.info["features"].items()}
        self.video_keys = [k for k, f in self.features.items() if f.dtype == "video"]
        self.tasks = _read_tasks(self.root)
        self.episodes: list[EpisodeInfo] = _read_episode_rows(self.root, self.features)
        self.stats: dict[str, dict[str, np.ndarray]] = {}
        if (self.root / STATS_PATH).exists():
            with open(self.root / STATS_PATH, encoding="utf-8") as fh:
                raw = json.load(fh)
            self.stats = {k: {s: np.asarray(v) for s, v in d.items()} for k, d in raw.items()}

    @property
    def num_episodes(self) -> int:
        """Committed episodes."""
        return len(self.episodes)

    @property
    def num_frames(self) -> int:
        """Committed frames."""
        return self.episodes[-1].to_index if self.episodes else 0

    def _keys(self, keys: Iterable[str] | None) -> list[str]:
        keys = list(self.features) if keys is None else list(keys)
        for k in keys:
            if k not in self.features:
                raise KeyError(f"unknown feature {k!r}")
        return keys

    def load_episode(self, index: int, keys: Iterable[str] | None = None) -> Episode:
        """Load one episode as numpy arrays (videos decoded to uint8 frames)."""
        if not 0 <= index < self.num_episodes:
            raise IndexError(f"episode {index} not in 0..{self.num_episodes - 1}")
        ep = self.episodes[index]
        keys = self._keys(keys)
        cols = sorted(
            {k for k in keys if k not in self.video_keys} | {"frame_index"},
            key=list(self.features).index,
        )
        table = pq.read_table(self.root / ep.data_path, columns=cols)
        frames = {k: _column_to_numpy(table.column(k), self.features[k]) for k in cols}
        for k in keys:
            if k in self.video_keys:
                video = decode_video(self.root / ep.video_paths[k])
                if len(video) != ep.length:
                    raise ValueError(f"{ep.video_paths[k]}: {len(video)} frames != {ep.length}")
                frames[k] = video
        return Episode(
            index=ep.index, task=ep.task, fps=self.fps, frames=frames, extras=dict(ep.extras)
        )

    def iter_frames(
        self, keys: Iterable[str] | None = None, episodes: Iterable[int] | None = None
    ) -> Iterator[dict[str, Any]]:
        """Yield frames (dicts incl. index columns and ``task``), streaming video decode."""
        keys = self._keys(keys)
        extra = [k for k in INDEX_KEYS if k not in keys]
        for i in range(self.num_episodes) if episodes is None else episodes:
            ep = self.episodes[i]
            cols = [
                k for k in self.features if (k in keys or k in extra) and k not in self.video_keys
            ]
            table = pq.read_table(self.root / ep.data_path, columns=cols)
            data = {k: _column_to_numpy(table.column(k), self.features[k]) for k in cols}
            videos = {
                k: _iter_video(self.root / ep.video_paths[k]) for k in keys if k in self.video_keys
            }
            for t in range(ep.length):
                frame: dict[str, Any] = {k: v[t] for k, v in data.items()}
                for k, it in videos.items():
                    frame[k] = next(it)
                frame["task"] = ep.task
                yield frame
            for it in videos.values():
                it.close()

    def decode_category(self, key: str, codes: Iterable[int] | np.ndarray) -> list[str]:
        """Map int codes of a categorical feature (e.g. ``control_mode``) to labels."""
        cats = self.features[key].categories
        if cats is None:
            raise ValueError(f"{key!r} is not categorical")
        return [cats[int(c)] for c in np.asarray(codes).ravel()]


def load_episode(root: str | Path, index: int, keys: Iterable[str] | None = None) -> Episode:
    """Convenience: ``EpisodeReader(root).load_episode(index, keys)``."""
    return EpisodeReader(root).load_episode(index, keys)
