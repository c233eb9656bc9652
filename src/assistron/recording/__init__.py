"""Episode recording in the LeRobotDataset v3 layout (pyarrow + PyAV; read by ``lerobot``).

The writer does not import ``lerobot``; lerobot's own ``LeRobotDataset`` reads what it writes,
and :class:`EpisodeReader` also reads datasets that lerobot wrote (several episodes per file).
``docs/recording.md`` has the layout under ``root``, its deviations from upstream v3, the crash
safety and the integrity checks; ``docs/decisions.md`` says why. A recorder killed at any point
leaves every completed episode readable; one writer per dataset (flock). A truncated, corrupted
or inconsistent file raises :class:`RecordingError` (a ``ValueError`` naming the file and the fix).

Modules: :mod:`~assistron.recording.schema` (constants, :class:`Feature`, :class:`VideoConfig`,
:class:`EpisodeInfo`, digests), ``stats``, ``video``, ``layout``, ``integrity``, ``writer`` and
``reader``. Everything public is importable from this package.
"""

from __future__ import annotations

from assistron.recording.reader import Episode, EpisodeReader, load_episode
from assistron.recording.schema import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    CONTROL_MODES,
    DATA_PATH,
    DATA_SHA,
    DYNAMIC_INFO_KEYS,
    EPISODES_PATH,
    EXTERIOR_KEY,
    INDEX_KEYS,
    INFO_PATH,
    JOINT_NAMES,
    LAYOUT_VERSION,
    LOCK_PATH,
    MARKER_PATH,
    QUANTILES,
    ROW_SHA,
    STATS_PATH,
    STATS_SHA,
    TASKS_PATH,
    VIDEO_PATH,
    WRIST_KEY,
    EpisodeInfo,
    Feature,
    RecordingError,
    VideoConfig,
    default_features,
    video_sha_key,
)
from assistron.recording.video import decode_video
from assistron.recording.writer import EpisodeWriter

__all__ = [
    "CHUNKS_SIZE",
    "CODEBASE_VERSION",
    "CONTROL_MODES",
    "DATA_PATH",
    "DATA_SHA",
    "DYNAMIC_INFO_KEYS",
    "EPISODES_PATH",
    "EXTERIOR_KEY",
    "INDEX_KEYS",
    "INFO_PATH",
    "JOINT_NAMES",
    "LAYOUT_VERSION",
    "LOCK_PATH",
    "MARKER_PATH",
    "QUANTILES",
    "ROW_SHA",
    "STATS_PATH",
    "STATS_SHA",
    "TASKS_PATH",
    "VIDEO_PATH",
    "WRIST_KEY",
    "Episode",
    "EpisodeInfo",
    "EpisodeReader",
    "EpisodeWriter",
    "Feature",
    "RecordingError",
    "VideoConfig",
    "decode_video",
    "default_features",
    "load_episode",
    "video_sha_key",
]
