"""Episode recording in the LeRobotDataset v3 layout (pyarrow + PyAV; read by ``lerobot``).

The writer is our own (it does not import ``lerobot``, which takes ~8 s to import): lerobot
0.7.1's ``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` keeps its data and
episode-metadata parquet files open across episodes and writes ``info.json`` in place, so a
killed recorder loses every episode of the session (measured in
``benchmarks/results/lerobot_dataset.json``; see ``docs/recording.md``). What it writes is checked
by lerobot's own ``LeRobotDataset`` in ``tests/sim/recording/test_lerobot_dataset.py``, and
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

Modules: :mod:`~assistron.sim.recording.schema` (the layout's constants, :class:`Feature`,
:class:`VideoConfig`, :class:`EpisodeInfo`, digests), :mod:`~assistron.sim.recording.stats`,
:mod:`~assistron.sim.recording.video` (encoding and decoding),
:mod:`~assistron.sim.recording.layout` (what each file holds),
:mod:`~assistron.sim.recording.integrity` (the checks on reading),
:mod:`~assistron.sim.recording.writer` and :mod:`~assistron.sim.recording.reader`. Everything
public is importable from this package.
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
