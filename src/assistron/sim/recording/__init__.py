"""Episode recording in the LeRobotDataset v3 layout (pyarrow + PyAV; read by ``lerobot``).

<<<<<<< HEAD
The writer does not import ``lerobot``; lerobot's own ``LeRobotDataset`` reads what it writes,
and :class:`EpisodeReader` also reads datasets that lerobot wrote (several episodes per file).
``docs/recording.md`` has the layout under ``root``, its deviations from upstream v3, the crash
safety and the integrity checks; ``docs/decisions.md`` says why. A recorder killed at any point
leaves every completed episode readable; one writer per dataset (flock). A truncated, corrupted
or inconsistent file raises :class:`RecordingError` (a ``ValueError`` naming the file and the fix).
=======
The writer is our own (it does not import ``lerobot``, which takes ~8 s to import): lerobot
0.7.1's ``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` keeps its data and
episode-metadata parquet files open across episodes and writes ``info.json`` in place, so a
killed recorder loses every episode of the session (measured in
``benchmarks/results/lerobot_dataset.json``; see ``docs/recording.md``). What it writes is checked
by lerobot's own ``LeRobotDataset`` in ``tests/sim/recording/test_lerobot_dataset.py``, and
:class:`EpisodeReader` also reads datasets that lerobot wrote (several episodes per file).
>>>>>>> arch3-testing

Modules: :mod:`~assistron.sim.recording.schema` (constants, :class:`Feature`, :class:`VideoConfig`,
:class:`EpisodeInfo`, digests), ``stats``, ``video``, ``layout``, ``integrity``, ``writer`` and
``reader``. Everything public is importable from this package.
"""

from __future__ import annotations

from assistron.sim.recording.reader import Episode, EpisodeReader, load_episode
from assistron.sim.recording.schema import (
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
from assistron.sim.recording.video import decode_video
from assistron.sim.recording.writer import EpisodeWriter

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
