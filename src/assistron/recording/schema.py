"""What a recording is made of: the layout's constants and paths, :class:`Feature` and its
validation, :class:`VideoConfig`, :class:`EpisodeInfo` and the digests every file is checked
against (the package docstring of :mod:`assistron.recording` describes the layout)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from assistron.errors import DataError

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


def _row_digest(row: Mapping[str, Any]) -> str:
    return _sha256(_canonical({k: v for k, v in row.items() if k != ROW_SHA}))


class _EpisodeCounts:
    """``num_episodes`` and the committed frame count, for the writer and the reader alike:
    both keep their committed episodes (in order) as ``_committed``."""

    _committed: list[EpisodeInfo]

    @property
    def num_episodes(self) -> int:
        """Committed episodes."""
        return len(self._committed)

    def _committed_frames(self) -> int:
        return self._committed[-1].to_index if self._committed else 0
