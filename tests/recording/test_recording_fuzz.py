"""Fuzz the recorded-episode reader: a truncated or corrupted file gives RecordingError, never a
crash, another exception, or data that differs from what was recorded.

Each example copies a small recorded dataset, damages one file (truncation, overwritten bytes
or flipped bits in a parquet, JSON or mp4 file), then reads everything back -- metadata,
every episode, the streamed frames, the stats -- comparing each piece with the clean dataset
as it arrives, and reopens the writer (which must neither crash nor launder the damage).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from assistron.recording import (
    EpisodeReader,
    EpisodeWriter,
    Feature,
    RecordingError,
    VideoConfig,
)

FEATURES = {
    "cam": Feature("video", (32, 48, 3)),
    "observation.state": Feature("float32", (4,)),
    "control_mode": Feature("int64", (1,), categories=("AUTO", "ASSIST")),
    "phase": Feature("string", (1,), default=""),
    "flag": Feature("bool", (1,)),
}
EPISODES = [("open the drawer", 6), ("put the grape in the drawer", 4)]


def _frame(ep: int, t: int) -> dict:
    rng = np.random.default_rng(10 * ep + t)
    xx = np.linspace(0, 255, 48)[None, :, None] * np.ones((32, 1, 3))
    return {
        "cam": np.clip(xx * 0.5 + 10 * t + 40 * ep, 0, 255).astype(np.uint8),
        "observation.state": rng.normal(size=4).astype(np.float32),
        "control_mode": ("AUTO", "ASSIST")[t % 2],
        "phase": f"p{t}" if t % 3 else "",
        "flag": bool(t % 2),
    }


def _read_everything(root: Path, truth: dict | None) -> dict:
    """Read the whole dataset; with ``truth``, assert each piece equals it as it is read."""
    out: dict = {}
    reader = EpisodeReader(root)
    out["meta"] = (
        reader.fps,
        reader.tasks,
        [(e.task, e.length, e.extras) for e in reader.episodes],
    )
    if truth is not None:
        assert out["meta"] == truth["meta"]
        assert reader.features == FEATURES | {
            k: reader.features[k]
            for k in ("timestamp", "frame_index", "episode_index", "index", "task_index")
        }
    for i in range(reader.num_episodes):
        ep = reader.load_episode(i)
        got = {k: np.asarray(v) for k, v in ep.frames.items()}
        out[f"ep{i}"] = got
        if truth is not None:
            want = truth[f"ep{i}"]
            assert got.keys() == want.keys() and ep.task == truth["meta"][1][i]
            for k in want:
                assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
    frames = list(reader.iter_frames())
    out["frames"] = len(frames)
    if truth is not None:
        assert len(frames) == truth["frames"]
        for f, (i, t) in zip(
            frames, [(i, t) for i, (_, n) in enumerate(EPISODES) for t in range(n)], strict=True
        ):
            for k, v in truth[f"ep{i}"].items():
                assert np.array_equal(np.asarray(f[k]), v[t]), k
    stats = reader.stats
    out["stats"] = stats
    if truth is not None:
        assert stats.keys() == truth["stats"].keys()
        for k in stats:
            assert stats[k].keys() == truth["stats"][k].keys()
            for s in stats[k]:
                assert np.array_equal(stats[k][s], truth["stats"][k][s]), (k, s)
    return out


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, dict, list[str]]:
    root = tmp_path_factory.mktemp("fuzz") / "ds"
    with EpisodeWriter(root, fps=15, features=FEATURES, video=VideoConfig(threads=1)) as w:
        for ep, (task, n) in enumerate(EPISODES):
            for t in range(n):
                w.add_frame(_frame(ep, t))
            w.save_episode(task, extras={"seed": ep})
    truth = _read_everything(root, None)
    files = sorted(
        str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.name[0] != "."
    )
    assert len(files) == 10  # info, stats, tasks, marker; per episode: row, data, video
    return root, truth, files


def _damage(path: Path, op: str, where: float, size: int, noise: bytes) -> None:
    data = bytearray(path.read_bytes())
    pos = min(int(where * len(data)), max(len(data) - 1, 0))
    if op == "truncate":
        data = data[:pos]
    elif op == "overwrite":
        chunk = (noise * (size // max(len(noise), 1) + 1))[:size] if noise else b"\0" * size
        data[pos : pos + size] = chunk
    elif op == "flip":
        for j, b in enumerate(noise[:8] or b"\x01"):
            data[(pos + 97 * j) % len(data)] ^= b or 1
    path.write_bytes(bytes(data))


def _check(root: Path, truth: dict) -> str:
    """Read and reopen a damaged copy; returns which outcome it had."""
    try:
        _read_everything(root, truth)
        outcome = "identical"
    except RecordingError as exc:
        assert str(root) in str(exc), f"error does not name the file: {exc}"
        outcome = "RecordingError"
    try:  # reopening must not crash, nor turn damage into data the reader accepts
        EpisodeWriter(root).close()
    except RecordingError as exc:
        assert str(root) in str(exc)
        return outcome
    try:
        _read_everything(root, truth)
    except RecordingError:
        pass
    return outcome


@settings(
    max_examples=70,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    data=st.data(),
    op=st.sampled_from(["truncate", "overwrite", "flip"]),
    where=st.floats(0.0, 1.0, allow_nan=False),
    size=st.integers(1, 64),
    noise=st.binary(min_size=0, max_size=16),
)
def test_damaged_file_gives_recording_error_or_identical_data(
    clean, data, op: str, where: float, size: int, noise: bytes
) -> None:
    src, truth, files = clean
    name = data.draw(st.sampled_from(files), label="file")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        shutil.copytree(src, root)
        _damage(root / name, op, where, size, noise)
        _check(root, truth)


@pytest.mark.parametrize(
    ("name", "where"),
    [
        ("meta/info.json", "EpisodeReader"),
        ("meta/assistron.json", "EpisodeReader"),
        ("meta/episodes/chunk-000/file-001.parquet", "EpisodeReader"),
        ("data/chunk-000/file-001.parquet", "load_episode"),
        ("videos/cam/chunk-000/file-001.mp4", "load_episode"),
        ("meta/stats.json", "stats"),
        ("meta/tasks.parquet", None),  # not read: the tasks come from the checked episode rows
    ],
)
def test_each_file_truncated_fails_where_documented(clean, tmp_path, name, where) -> None:
    src, truth, _ = clean
    root = tmp_path / "ds"
    shutil.copytree(src, root)
    path = root / name
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    if where is None:
        _read_everything(root, truth)
        with EpisodeWriter(root):  # reopening rebuilds tasks.parquet from the episode rows
            pass
        assert EpisodeReader(root).tasks == truth["meta"][1]
        return
    if where == "EpisodeReader":
        with pytest.raises(RecordingError, match=name.split("/")[-1]):
            EpisodeReader(root)
        return
    reader = EpisodeReader(root)
    reader.load_episode(0)  # the other episode is untouched
    if where == "load_episode":
        with pytest.raises(RecordingError, match=r"SHA-256|corrupted"):
            reader.load_episode(1)
        with pytest.raises(RecordingError):
            list(reader.iter_frames(episodes=[1]))
    else:
        with pytest.raises(RecordingError, match="EpisodeWriter"):
            _ = reader.stats
        EpisodeWriter(root).close()  # the documented repair
        _read_everything(root, truth)


def test_unverified_dataset_still_gets_structural_checks(clean, tmp_path) -> None:
    """A dataset from another writer (no meta/assistron.json, no digest columns) is not
    hash-checked, but a truncated file still raises RecordingError, not a pyarrow/PyAV error."""
    import pyarrow.parquet as pq

    src, truth, _ = clean
    root = tmp_path / "ds"
    shutil.copytree(src, root)
    (root / "meta/assistron.json").unlink()
    for p in (root / "meta/episodes").rglob("*.parquet"):
        table = pq.read_table(p)
        pq.write_table(table.drop([c for c in table.column_names if c.startswith("assistron/")]), p)
    reader = EpisodeReader(root)
    assert not reader.episodes[0].sha256
    _read_everything(root, truth)  # intact: identical, digests or not
    data, video = (
        root / "data/chunk-000/file-000.parquet",
        root / "videos/cam/chunk-000/file-001.mp4",
    )
    data.write_bytes(data.read_bytes()[:100])
    with pytest.raises(RecordingError, match="not a readable parquet"):
        reader.load_episode(0, keys=["observation.state"])
    video.write_bytes(video.read_bytes()[: len(video.read_bytes()) // 3])
    with pytest.raises(RecordingError, match=r"decode|frames"):
        reader.load_episode(1, keys=["cam"])
