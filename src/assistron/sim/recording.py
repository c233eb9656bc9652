"""Episode recording in the LeRobotDataset v3 layout (pyarrow + PyAV; read by ``lerobot``).

The writer is our own (it does not import ``lerobot``, which takes ~8 s to import): lerobot
0.7.1's ``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` keeps its data and
episode-metadata parquet files open across episodes and writes ``info.json`` in place, so a
killed recorder loses every episode of the session (measured in
``benchmarks/results/lerobot_dataset.json``; see ``docs/recording.md``). What it writes is checked
by lerobot's own ``LeRobotDataset`` in ``tests/sim/test_lerobot_dataset.py``, and
:class:`EpisodeReader` also reads datasets that lerobot wrote (several episodes per file).

Layout under ``root`` (``E`` = episode index, ``c = E // chunks_size``, ``f = E % chunks_size``,
formatted ``{:03d}`` exactly as upstream's templates)::

    meta/info.json                     codebase_version "v3.0", fps, features, totals, templates
    meta/stats.json                    per-feature mean/std/min/max/count/q01/q10/q50/q90/q99
    meta/tasks.parquet                 task (pandas index) -> task_index
    meta/episodes/chunk-c/file-f.parquet   one row: episode E's index/length/offsets/stats/extras
    meta/assistron.json                this layout's version, video settings, integrity anchor
    data/chunk-c/file-f.parquet        episode E's frames (non-video features + index columns)
    videos/<video_key>/chunk-c/file-f.mp4  episode E's frames of one camera (H.264, yuv420p)

Deviations from upstream v3:

* One episode per data / video / episode-metadata file: upstream packs several episodes into a
  file until ``data_files_size_in_mb`` / ``video_files_size_in_mb``. The path templates and
  chunk/file columns are upstream's, so an upstream reader resolves the same files; every
  ``videos/<key>/from_timestamp`` is 0.
* Default codec is libx264 (upstream: libsvtav1), GOP 15 frames (upstream: 2), CRF 23.
* ``control_mode`` is an int64 code; its labels are in the feature's ``categories`` (extra key).
* Extra columns in the episode row: ``task_index``, ``extras`` (a JSON object string), exact
  image histograms ``assistron/histogram/<key>`` (3 x 256 counts) and SHA-256 digests
  ``assistron/sha256/...`` of the row itself, its data file, its videos and the ``stats.json``
  written with it.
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
recorder killed at any point leaves every completed episode readable (by this reader and by
lerobot's); a reopened writer deletes stale temp files and orphans and repairs ``info.json``,
``stats.json`` and ``tasks.parquet``. One writer per dataset (flock).

Integrity: :class:`EpisodeReader` raises :class:`RecordingError` (a ``ValueError`` naming the
file and the fix) for a truncated, corrupted or inconsistent file; it never returns altered
data for a dataset this writer made: ``meta/assistron.json`` (self-hashed) pins the static part
of ``info.json`` and the first episode whose row carries digests, and every digest is checked
before a file's content is used. Datasets written by others (or by layout 1 of this module) get
the structural checks only.
"""

from __future__ import annotations

import fcntl
import hashlib
import io
import json
import logging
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

from assistron.errors import DataError, MissingFileError
from assistron.files import atomic_write_bytes, fsync_path, fsync_write, tmp_name

logger = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
LAYOUT_VERSION = 2
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
MARKER_PATH = "meta/assistron.json"
LOCK_PATH = "meta/.writer.lock"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
CONTROL_MODES = ("AUTO", "ASSIST", "VOICE", "STOP", "EXPERT")
EXTERIOR_KEY = "observation.images.exterior"
WRIST_KEY = "observation.images.wrist"
INDEX_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
#: info.json keys that change with every saved episode; the rest is fixed at creation
DYNAMIC_INFO_KEYS = ("total_episodes", "total_frames", "total_tasks", "splits")
_HIST_PREFIX = "assistron/histogram/"
_SHA_PREFIX = "assistron/sha256/"
ROW_SHA = _SHA_PREFIX + "row"
DATA_SHA = _SHA_PREFIX + "data"
STATS_SHA = _SHA_PREFIX + "stats"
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
_FIX = "re-record the episode, or restore the file from a copy"


class RecordingError(DataError):
    """A recording on disk is truncated, corrupted or inconsistent; the message names the file
    and what to do. Raised by :class:`EpisodeReader` (and by :class:`EpisodeWriter` when it
    reopens such a dataset) instead of returning altered data. A ``ValueError`` (and a
    :class:`~assistron.errors.UserError`: the CLI prints it without a traceback)."""


def video_sha_key(video_key: str) -> str:
    """Episode-row column holding the SHA-256 of ``video_key``'s video file."""
    return f"{_SHA_PREFIX}videos/{video_key}"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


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
            if min(self.shape[:2]) < 2:
                raise ValueError(f"video height/width must be >= 2, got {self.shape}")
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

    def stored(self) -> dict[str, Any]:
        """The settings that define the files (kept in ``meta/assistron.json``)."""
        return {"codec": self.codec, "pix_fmt": self.pix_fmt, "crf": self.crf, "gop": self.gop}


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


def _hf_feature(ft: Feature) -> dict[str, Any]:
    """The ``datasets`` feature JSON upstream stores in the data files' schema metadata."""
    value = {"dtype": ft.dtype, "_type": "Value"}
    if ft.shape == (1,):
        return value
    return {"feature": value, "length": ft.shape[0], "_type": "List"}


def _chunk_file(ep: int, chunks_size: int) -> dict[str, int]:
    return {"chunk_index": ep // chunks_size, "file_index": ep % chunks_size}


def _json_bytes(obj: Any) -> bytes:
    return json.dumps(obj, indent=4, ensure_ascii=False).encode()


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


def _row_stat(stat: str, value: np.ndarray) -> list[Any]:
    """An episode-row stats cell as upstream stores it: nested lists, ``count`` as int64."""
    if stat == "count":
        return [int(v) for v in np.asarray(value).ravel()]
    return np.asarray(value, dtype=np.float64).tolist()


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

    def finish(self) -> str:
        """Flush and close; returns the file's SHA-256."""
        for packet in self.stream.encode(None):
            self.container.mux(packet)
        self.container.close()
        with open(self.path, "rb+") as fh:
            data = fh.read()
            os.fsync(fh.fileno())
        return _sha256(data)

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # best effort clean-up of a half-written file
            pass
        self.path.unlink(missing_ok=True)


def _iter_video_bytes(
    data: bytes, source: str, window: tuple[float, float] | None = None, fps: int = 1
) -> Iterator[np.ndarray]:
    """Decode RGB frames from an mp4 in memory; ``window`` = (from_s, to_s) keeps that segment.

    Raises RecordingError naming ``source`` when the file does not decode."""
    try:
        with av.open(io.BytesIO(data)) as container:
            stream = container.streams.video[0]
            for i, frame in enumerate(container.decode(stream)):
                if window is not None:
                    t = frame.time if frame.time is not None else i / fps
                    half = 0.5 / fps
                    if t < window[0] - half:
                        continue
                    if t >= window[1] - half:
                        break
                yield frame.to_ndarray(format="rgb24")
    except RecordingError:
        raise
    except Exception as exc:  # PyAV raises FFmpegError subclasses, IndexError (no stream), ...
        raise RecordingError(f"{source}: video does not decode ({exc}); {_FIX}") from exc


def decode_video(path: str | Path) -> np.ndarray:
    """Decode a whole video file to a (T, H, W, 3) uint8 array."""
    path = Path(path)
    frames = list(_iter_video_bytes(_read_bytes(path), str(path)))
    if not frames:
        raise RecordingError(f"no frames decoded from {path}; {_FIX}")
    return np.stack(frames)


# ----------------------------------------------------------------------------------- metadata


@dataclass(frozen=True)
class EpisodeInfo:
    """Metadata of one committed episode. ``sha256``: digests of its files (``"data"`` and the
    video keys) when the row carries them; ``video_window``: (from_s, to_s) of the episode in
    each video file (upstream packs several episodes into one file)."""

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
    sha256: dict[str, str] = field(default_factory=dict, repr=False)
    video_window: dict[str, tuple[float, float]] = field(default_factory=dict, repr=False)
    stats_sha256: str | None = field(default=None, repr=False)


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


def _row_digest(row: Mapping[str, Any]) -> str:
    return _sha256(_canonical({k: v for k, v in row.items() if k != ROW_SHA}))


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


def _type_ok(actual: pa.DataType, ft: Feature) -> bool:
    want = _arrow_type(ft)
    if actual == want:
        return True
    if ft.dtype == "string":
        return actual in (pa.string(), pa.large_string())
    if ft.shape != (1,) and (pa.types.is_list(actual) or pa.types.is_large_list(actual)):
        return actual.value_type == _ARROW[ft.dtype]
    return False


def _column_to_numpy(col: pa.ChunkedArray, ft: Feature) -> np.ndarray:
    if ft.dtype == "string":
        return np.asarray([str(v) for v in col.to_pylist()], dtype=object)
    arr = col.combine_chunks()
    if ft.shape == (1,):
        return arr.to_numpy(zero_copy_only=False).astype(ft.dtype, copy=False)
    if pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type):
        lengths = arr.value_lengths().to_numpy(zero_copy_only=False)
        if len(lengths) and (lengths != ft.shape[0]).any():
            raise ValueError(f"list lengths differ from the feature's shape {ft.shape}")
    flat = arr.flatten().to_numpy(zero_copy_only=False).astype(ft.dtype, copy=False)
    return flat.reshape(len(arr), ft.shape[0])


def _load_columns(
    root: Path, ep: EpisodeInfo, features: Mapping[str, Feature], keys: list[str], fps: int
) -> dict[str, np.ndarray]:
    """Episode ``ep``'s non-video columns ``keys`` (plus frame_index), checked."""
    path = root / ep.data_path
    data = _read_bytes(path)
    _check_sha(data, ep.sha256.get("data"), path)
    wanted = sorted(set(keys) | {"frame_index", "episode_index"}, key=list(features).index)
    try:
        file_schema = pq.read_schema(pa.BufferReader(data))
    except Exception as exc:
        raise RecordingError(f"{path} is not a readable parquet file ({exc}); {_FIX}") from exc
    for k in wanted:
        if k not in file_schema.names:
            raise RecordingError(f"{path} has no column {k!r}; {_FIX}")
        if not _type_ok(file_schema.field(k).type, features[k]):
            raise RecordingError(
                f"{path}: column {k!r} is {file_schema.field(k).type}, expected "
                f"{_arrow_type(features[k])}; {_FIX}"
            )
    table = _parse_parquet(data, path, columns=wanted)
    try:
        ep_col = table.column("episode_index").to_numpy()
        if not (ep_col == ep.index).all():  # upstream: several episodes per file
            table = table.filter(pa.array(ep_col == ep.index))
        out = {k: _column_to_numpy(table.column(k), features[k]) for k in wanted}
    except Exception as exc:
        raise RecordingError(f"{path}: columns do not decode ({exc!r}); {_FIX}") from exc
    n = len(out["frame_index"])
    if n != ep.length:
        raise RecordingError(
            f"{path}: episode {ep.index} has {n} rows, its episode row says {ep.length}; {_FIX}"
        )
    if not np.array_equal(out["frame_index"], np.arange(n)):
        raise RecordingError(f"{path}: frame_index of episode {ep.index} is not 0..{n - 1}")
    if "index" in out and not np.array_equal(out["index"], np.arange(ep.from_index, ep.to_index)):
        raise RecordingError(f"{path}: index of episode {ep.index} differs from its episode row")
    if "timestamp" in out and np.abs(out["timestamp"] - np.arange(n) / fps).max() > 1e-3:
        raise RecordingError(f"{path}: timestamps of episode {ep.index} are not frame_index / fps")
    return {k: v for k, v in out.items() if k in keys or k == "frame_index"}


def _video_frames(root: Path, ep: EpisodeInfo, key: str, fps: int) -> Iterator[np.ndarray]:
    path = root / ep.video_paths[key]
    data = _read_bytes(path)
    _check_sha(data, ep.sha256.get(key), path)
    window = ep.video_window.get(key)
    if window is not None and window[0] == 0 and ep.sha256:
        window = None  # one episode per file (this writer): every frame is the episode's
    return _iter_video_bytes(data, str(path), window, fps)


def _load_video(root: Path, ep: EpisodeInfo, key: str, feature: Feature, fps: int) -> np.ndarray:
    frames = list(_video_frames(root, ep, key, fps))
    path = ep.video_paths[key]
    if len(frames) != ep.length:
        raise RecordingError(f"{root / path}: {len(frames)} frames != {ep.length}; {_FIX}")
    video = np.stack(frames)
    if video.shape[1:] != feature.shape:
        raise RecordingError(f"{root / path}: frames are {video.shape[1:]}, not {feature.shape}")
    return video


# ----------------------------------------------------------------------------------- writer


class EpisodeWriter:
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

    def _open(self, fps, features, video_keys, robot_type, video) -> None:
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
        self._stored_info: dict[str, Any] | None = None
        marker = None
        if (self.root / INFO_PATH).exists():
            info = _read_info(self.root)
            marker = _read_marker(self.root, info)
            stored = {
                k: v for k, v in _parse_features(info, self.root).items() if k not in INDEX_KEYS
            }
            if int(info["fps"]) != fps:
                raise ValueError(f"fps {fps} != stored fps {info['fps']} in {self.root}")
            if feats is not None and _strip(feats) != _strip(stored):
                raise ValueError(f"features differ from those stored in {self.root}")
            feats = stored
            self.robot_type = info.get("robot_type")
            self.chunks_size = int(info.get("chunks_size", CHUNKS_SIZE))
            if marker is not None:
                self._stored_info = _static_info(info)
                kept = VideoConfig(**marker["video"])
                if video is not None and video.stored() != kept.stored():
                    raise ValueError(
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
        self._episodes = _read_episode_rows(self.root, feats, marker)
        for ep in self._episodes:
            if any("histogram" not in ep.stats.get(k, {}) for k in self.video_keys):
                raise RecordingError(
                    f"{self.root} was not written by EpisodeWriter (episode {ep.index} has no "
                    "exact image histograms): append with lerobot's LeRobotDataset.resume, or "
                    "record into a new root"
                )
        self._remove_orphans()
        tasks = _tasks_from_rows(self.root, self._episodes)
        self.tasks = tasks if tasks is not None else _read_tasks(self.root)
        self._history: dict[str, list[np.ndarray]] = {k: [] for k in self._numeric_keys()}
        self._hist: dict[str, np.ndarray] = {
            k: np.zeros((3, 256), np.int64) for k in self.video_keys
        }
        for ep in self._episodes:
            cols = _load_columns(self.root, ep, self._all_features, list(self._history), self.fps)
            for k in self._history:
                self._history[k].append(cols[k])
            for k in self.video_keys:
                self._hist[k] += ep.stats[k]["histogram"]
        self._buffer: dict[str, _Column | list[str]] = {}
        self._encoders: dict[str, _VideoEncoder] = {}
        self._num_frames = 0
        # creates or repairs (a crash may have left info/stats one episode behind, or an
        # unreferenced task in tasks.parquet)
        self._write_info()
        if marker is None:
            self._write_marker(first_verified=len(self._episodes))
        if self._episodes:
            atomic_write_bytes(self.root / STATS_PATH, self._stats_bytes())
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
            self._buffer = {
                k: [] if f.dtype == "string" else _Column(f.dtype)
                for k, f in self.features.items() if k not in self.video_keys
            }  # fmt: skip
            ep = len(self._episodes)
            for k in self.video_keys:
                path = self.root / VIDEO_PATH.format(
                    video_key=k, **_chunk_file(ep, self.chunks_size)
                )
                self._encoders[k] = _VideoEncoder(
                    tmp_name(path), self.fps, self.features[k].shape, self.video_config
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
        video_sha = {k: enc.finish() for k, enc in self._encoders.items()}
        cols: dict[str, np.ndarray] = {}
        for k in self._buffer:
            buf = self._buffer[k]
            cols[k] = buf.array() if isinstance(buf, _Column) else np.asarray(buf, dtype=object)
        cols["timestamp"] = (np.arange(n) / self.fps).astype(np.float32)
        cols["frame_index"] = np.arange(n, dtype=np.int64)
        cols["episode_index"] = np.full(n, ep, dtype=np.int64)
        cols["index"] = np.arange(start, start + n, dtype=np.int64)
        cols["task_index"] = np.full(n, task_index, dtype=np.int64)
        data_path = self.root / DATA_PATH.format(**loc)
        data_sha = _write_parquet(data_path, self._data_table(cols))

        # 2. episode stats, the dataset's new stats.json, the episode row (with digests)
        ep_stats: dict[str, dict[str, np.ndarray]] = {}
        for k in self._numeric_keys():
            ep_stats[k] = _numeric_stats(cols[k].reshape(n, -1))
        for k, enc in self._encoders.items():
            ep_stats[k] = _histogram_stats(enc.hist, n)
        history = {k: [*v, cols[k]] for k, v in self._history.items()}
        hist = {k: h + self._encoders[k].hist for k, h in self._hist.items()}
        stats_bytes = self._stats_bytes(history, hist, start + n)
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
                row[f"stats/{k}/{s}"] = _row_stat(s, v)
        for k, enc in self._encoders.items():
            row[_HIST_PREFIX + k] = enc.hist.ravel().tolist()
        row["extras"] = extras_json
        row[DATA_SHA] = data_sha
        for k, sha in video_sha.items():
            row[video_sha_key(k)] = sha
        row[STATS_SHA] = _sha256(stats_bytes)
        row[ROW_SHA] = _row_digest(row)
        ep_path = self.root / EPISODES_PATH.format(**loc)
        _write_parquet(ep_path, pa.Table.from_pylist([row]))

        # 3. commit: files in place, episode row last; then tasks, info and stats
        if new_task:
            _atomic_write_parquet(self.root / TASKS_PATH, _tasks_table([*self.tasks, task]))
        os.replace(tmp_name(data_path), data_path)
        for enc in self._encoders.values():
            final = enc.path.with_name(enc.path.name.rsplit(".tmp-", 1)[0])
            os.replace(enc.path, final)
        os.replace(tmp_name(ep_path), ep_path)
        dirs = {data_path.parent, ep_path.parent, *(e.path.parent for e in self._encoders.values())}
        for d in dirs:
            fsync_path(d)

        if new_task:
            self.tasks.append(task)
        self._history = history
        self._hist = hist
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
                sha256={"data": data_sha, **video_sha},
                video_window={k: (0.0, n / self.fps) for k in self.video_keys},
                stats_sha256=row[STATS_SHA],
            )
        )
        self._encoders = {}
        self._buffer = {}
        self._num_frames = 0
        self._write_info()
        atomic_write_bytes(self.root / STATS_PATH, stats_bytes)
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
        arrays, fields, hf = [], [], {}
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
            hf[k] = _hf_feature(ft)
        meta = {b"huggingface": json.dumps({"info": {"features": hf}}).encode()}
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))

    def _video_info(self, ft: Feature) -> dict[str, Any]:
        """The ``info`` block lerobot 0.7 writes for a video feature."""
        cfg = self.video_config
        return {
            "video.height": ft.shape[0],
            "video.width": ft.shape[1],
            "video.codec": _CODEC_NAMES.get(cfg.codec, cfg.codec),
            "video.pix_fmt": cfg.pix_fmt,
            "video.fps": self.fps,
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

    def _write_info(self) -> None:
        n = len(self._episodes)
        if self._stored_info is not None:  # fixed at creation; verified against the marker
            static = dict(self._stored_info)
        else:
            feats: dict[str, Any] = {}
            for k, ft in self._all_features.items():
                d = ft.to_json()
                if ft.dtype == "video":
                    d["info"] = self._video_info(ft)
                feats[k] = d
            static = {
                "codebase_version": CODEBASE_VERSION,
                "robot_type": self.robot_type,
                "chunks_size": self.chunks_size,
                "data_files_size_in_mb": 100,
                "video_files_size_in_mb": 200,
                "fps": self.fps,
                "data_path": DATA_PATH,
                "video_path": VIDEO_PATH if self.video_keys else None,
                "features": feats,
            }
        dynamic = {
            "total_episodes": n,
            "total_frames": self.total_frames,
            "total_tasks": len(self.tasks),
            "splits": {"train": f"0:{n}"} if n else {},
        }
        order = ("codebase_version", "robot_type", *DYNAMIC_INFO_KEYS[:3], "chunks_size")
        info = {k: (dynamic | static)[k] for k in order}
        info.update({k: v for k, v in (dynamic | static).items() if k not in info})
        atomic_write_bytes(self.root / INFO_PATH, _json_bytes(info))
        self._stored_info = _static_info(info)

    def _write_marker(self, first_verified: int) -> None:
        body = {
            "layout_version": LAYOUT_VERSION,
            "writer": "assistron.sim.recording.EpisodeWriter",
            "files_per_episode": 1,
            "file_index": "chunk_index = episode // chunks_size, "
            "file_index = episode % chunks_size; one episode per data/video/meta file",
            "first_verified_episode": first_verified,
            "video": self.video_config.stored(),
            "info_sha256": _sha256(_canonical(self._stored_info)),
        }
        marker = {**body, "sha256": _sha256(_canonical(body))}
        atomic_write_bytes(self.root / MARKER_PATH, _json_bytes(marker))

    def _stats_bytes(
        self,
        history: Mapping[str, list[np.ndarray]] | None = None,
        hist: Mapping[str, np.ndarray] | None = None,
        total: int | None = None,
    ) -> bytes:
        history = self._history if history is None else history
        hist = self._hist if hist is None else hist
        total = self.total_frames if total is None else total
        stats: dict[str, dict[str, np.ndarray]] = {}
        for k in self._all_features:
            if k in history:
                x = np.concatenate(history[k])
                stats[k] = _numeric_stats(x.reshape(len(x), -1))
            elif k in hist:
                stats[k] = _histogram_stats(hist[k], total)
        return _json_bytes(_jsonable(stats))

    def _read_tasks_quietly(self) -> list[str] | None:
        try:
            return _read_tasks(self.root)
        except RecordingError:
            return None

    def _remove_orphans(self) -> None:
        """Delete files of episodes that were never committed (a crash inside save_episode)."""
        n = len(self._episodes)
        keep = {self.root / e.data_path for e in self._episodes}
        for e in self._episodes:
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


def _strip(feats: Mapping[str, Feature]) -> dict[str, tuple[Any, ...]]:
    return {k: (f.dtype, f.shape, f.categories) for k, f in feats.items()}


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
    """Read a LeRobotDataset v3 directory (ours or lerobot's); sees committed episodes only.

    Raises :class:`~assistron.errors.MissingFileError` (a FileNotFoundError) when ``root``
    holds no ``meta/info.json`` and
    :class:`RecordingError` (a ValueError naming the file and the fix) when a file is truncated,
    corrupted or inconsistent -- at construction for the metadata, in :meth:`load_episode` /
    :meth:`iter_frames` for an episode's data and videos, on first access of :attr:`stats`.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not (self.root / INFO_PATH).exists():
            raise MissingFileError(
                f"{self.root / INFO_PATH} not found: no recording at {self.root} (record one "
                "with `assistron sim expert` or `assistron policy record`)"
            )
        self.info = _read_info(self.root)
        self.marker = _read_marker(self.root, self.info)
        self.features = _parse_features(self.info, self.root)
        self.fps = int(self.info["fps"])
        missing = [k for k in ("frame_index", "episode_index") if k not in self.features]
        if missing:
            raise RecordingError(f"{self.root / INFO_PATH}: features lack {missing}; {_FIX}")
        self.video_keys = [k for k, f in self.features.items() if f.dtype == "video"]
        episodes = _read_episode_rows(self.root, self.features, self.marker)
        self.tasks, self.episodes = _resolve_tasks(self.root, episodes)
        self._stats: dict[str, dict[str, np.ndarray]] | None = None

    @property
    def stats(self) -> dict[str, dict[str, np.ndarray]]:
        """``meta/stats.json`` as arrays (checked against the last episode row's digest)."""
        if self._stats is None:
            self._stats = self._read_stats()
        return self._stats

    def _read_stats(self) -> dict[str, dict[str, np.ndarray]]:
        path = self.root / STATS_PATH
        if not self.episodes or not path.exists():
            return {}
        data = _read_bytes(path)
        want = self.episodes[-1].stats_sha256
        if want is not None and _sha256(data) != want:
            raise RecordingError(
                f"{path} does not match the committed episodes (the recorder stopped while "
                "saving, or the file is corrupted): open the dataset once with "
                "EpisodeWriter(root) to rebuild it"
            )
        try:
            raw = json.loads(data.decode("utf-8"))
            return {
                str(k): {str(s): np.asarray(v, dtype=np.float64) for s, v in d.items()}
                for k, d in raw.items()
            }
        except Exception as exc:
            raise RecordingError(
                f"{path} is not valid stats JSON ({exc!r}): open the dataset once with "
                "EpisodeWriter(root) to rebuild it"
            ) from exc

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
        cols = [k for k in keys if k not in self.video_keys]
        frames = _load_columns(self.root, ep, self.features, cols, self.fps)
        for k in keys:
            if k in self.video_keys:
                frames[k] = _load_video(self.root, ep, k, self.features[k], self.fps)
        return Episode(
            index=ep.index, task=ep.task, fps=self.fps, frames=frames, extras=dict(ep.extras)
        )

    def iter_frames(
        self, keys: Iterable[str] | None = None, episodes: Iterable[int] | None = None
    ) -> Iterator[dict[str, Any]]:
        """Yield frames (dicts incl. index columns and ``task``), streaming video decode."""
        keys = self._keys(keys)
        extra = [k for k in INDEX_KEYS if k not in keys and k in self.features]
        for i in range(self.num_episodes) if episodes is None else episodes:
            ep = self.episodes[i]
            cols = [k for k in self.features if (k in keys or k in extra)]
            cols = [k for k in cols if k not in self.video_keys]
            data = _load_columns(self.root, ep, self.features, cols, self.fps)
            videos = {k: _video_frames(self.root, ep, k, self.fps) for k in keys
                      if k in self.video_keys}  # fmt: skip
            try:
                for t in range(ep.length):
                    frame: dict[str, Any] = {k: v[t] for k, v in data.items()}
                    for k, it in videos.items():
                        img = next(it, None)
                        if img is None or img.shape != self.features[k].shape:
                            raise RecordingError(
                                f"{self.root / ep.video_paths[k]}: frame {t} is missing or has "
                                f"the wrong shape; {_FIX}"
                            )
                        frame[k] = img
                    frame["task"] = ep.task
                    yield frame
            finally:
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
