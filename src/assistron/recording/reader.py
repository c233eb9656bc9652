"""Reading a recording: :class:`EpisodeReader` over a LeRobotDataset v3 directory (ours or
lerobot's), committed episodes only, every file checked before its content is used."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from assistron.errors import MissingFileError
from assistron.recording.integrity import (
    _check_sha,
    _parse_features,
    _parse_parquet,
    _read_bytes,
    _read_episode_rows,
    _read_info,
    _read_marker,
    _resolve_tasks,
)
from assistron.recording.schema import (
    _ARROW,
    _FIX,
    INDEX_KEYS,
    INFO_PATH,
    STATS_PATH,
    EpisodeInfo,
    Feature,
    RecordingError,
    _arrow_type,
    _EpisodeCounts,
    _sha256,
)
from assistron.recording.video import _iter_video_bytes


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


class EpisodeReader(_EpisodeCounts):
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
    def _committed(self) -> list[EpisodeInfo]:  # type: ignore[override]
        return self.episodes

    @property
    def num_frames(self) -> int:
        """Committed frames."""
        return self._committed_frames()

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
            videos = {
                k: _video_frames(self.root, ep, k, self.fps) for k in keys if k in self.video_keys
            }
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
