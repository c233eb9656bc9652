"""Tests for assistron.recording (LeRobotDataset v3 style episode recording)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from assistron import recording
from assistron.recording import (
    CONTROL_MODES,
    EXTERIOR_KEY,
    WRIST_KEY,
    EpisodeReader,
    EpisodeWriter,
    Feature,
    VideoConfig,
    default_features,
    load_episode,
)

SRC = Path(recording.__file__).resolve().parents[2]  # src/ (recording is a package)

# Shared by the tests and the crash subprocesses: a deterministic, smooth test episode.
FRAMES_SRC = """
import numpy as np
from assistron.recording import Feature, VideoConfig, default_features

MODES = ("AUTO", "ASSIST", "VOICE", "STOP", "EXPERT")
FEATURES = default_features(
    extras={"p_it": Feature("float32", (1,)), "phase": Feature("string", (1,), default="")}
)
VIDEO = VideoConfig(threads=1)


def make_frame(ep, t):
    yy, xx = np.mgrid[0:224, 0:224].astype(np.float64)
    r = 128 + 60 * np.sin(2 * np.pi * (xx + 3 * t) / 224.0 + ep)
    g = 128 + 60 * np.cos(2 * np.pi * (yy - 2 * t) / 224.0)
    b = 40 + 150 * (xx + yy) / 446.0
    ext = np.stack([r, g, b], -1).round().astype(np.uint8)
    rng = np.random.default_rng(1000 * ep + t)
    frame = {
        "observation.images.exterior": ext,
        "observation.images.wrist": np.ascontiguousarray(ext[::-1, :, ::-1]),
        "observation.state": rng.normal(size=8).astype(np.float32),
        "action": rng.normal(scale=0.3, size=8).astype(np.float32),
        "gripper_state": float(t % 3 == 0),
        "control_mode": MODES[(ep + t) % 5],
        "p_it": float(rng.uniform()),
    }
    if t % 2:
        frame["phase"] = f"phase-{t}"
    return frame


def episode_length(ep):
    return 8 + 3 * ep
"""
exec(FRAMES_SRC)  # defines FEATURES, VIDEO, make_frame, episode_length

FEATURES = globals()["FEATURES"]
VIDEO = globals()["VIDEO"]
make_frame = globals()["make_frame"]
episode_length = globals()["episode_length"]


def write_episodes(root: Path, episodes: range, task: str = "open the drawer") -> None:
    with EpisodeWriter(root, fps=15, features=FEATURES, video=VIDEO) as w:
        for ep in episodes:
            for t in range(episode_length(ep)):
                w.add_frame(make_frame(ep, t))
            assert w.save_episode(f"{task} {ep % 2}", extras={"seed": ep}) == ep


def check_episode(reader: EpisodeReader, ep: int) -> None:
    """Episode ``ep`` matches make_frame exactly (numbers) / closely (video)."""
    got = reader.load_episode(ep)
    n = episode_length(ep)
    want = [make_frame(ep, t) for t in range(n)]
    assert len(got) == n
    assert got.task == f"open the drawer {ep % 2}"
    assert got.extras == {"seed": ep}
    for key in ("observation.state", "action"):
        assert got[key].dtype == np.float32 and got[key].shape == (n, 8)
        np.testing.assert_array_equal(got[key], np.stack([w[key] for w in want]))
    np.testing.assert_array_equal(got["gripper_state"], [w["gripper_state"] for w in want])
    np.testing.assert_array_equal(got["p_it"], np.float32([w["p_it"] for w in want]))
    modes = reader.decode_category("control_mode", got["control_mode"])
    assert modes == [w["control_mode"] for w in want]
    assert list(got["phase"]) == [w.get("phase", "") for w in want]
    np.testing.assert_array_equal(got["frame_index"], np.arange(n))
    np.testing.assert_array_equal(got["episode_index"], np.full(n, ep))
    np.testing.assert_allclose(got["timestamp"], np.arange(n) / 15, atol=1e-6)
    start = sum(episode_length(e) for e in range(ep))
    np.testing.assert_array_equal(got["index"], np.arange(start, start + n))
    for key in (EXTERIOR_KEY, WRIST_KEY):
        video = got[key]
        assert video.dtype == np.uint8 and video.shape == (n, 224, 224, 3)
        truth = np.stack([w[key] for w in want]).astype(np.float64)
        mae = np.abs(video.astype(np.float64) - truth).mean()
        assert mae < 3.0, (key, mae)


# ----------------------------------------------------------------------------- round trip


def test_round_trip_layout_and_content(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_episodes(root, range(2))
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    assert files == [
        "data/chunk-000/file-000.parquet",
        "data/chunk-000/file-001.parquet",
        "meta/.writer.lock",
        "meta/assistron.json",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/episodes/chunk-000/file-001.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        f"videos/{EXTERIOR_KEY}/chunk-000/file-000.mp4",
        f"videos/{EXTERIOR_KEY}/chunk-000/file-001.mp4",
        f"videos/{WRIST_KEY}/chunk-000/file-000.mp4",
        f"videos/{WRIST_KEY}/chunk-000/file-001.mp4",
    ]
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == 15
    assert info["total_episodes"] == 2 and info["total_tasks"] == 2
    assert info["total_frames"] == episode_length(0) + episode_length(1)
    assert info["splits"] == {"train": "0:2"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"].startswith("videos/{video_key}/chunk-{chunk_index:03d}")
    feats = info["features"]
    assert feats[EXTERIOR_KEY]["dtype"] == "video"
    assert feats[EXTERIOR_KEY]["shape"] == [224, 224, 3]
    assert feats[EXTERIOR_KEY]["info"]["video.codec"] == "h264"
    assert feats["observation.state"] == {
        "dtype": "float32",
        "shape": [8],
        "names": [f"joint_{i}" for i in range(1, 8)] + ["gripper"],
    }
    assert feats["control_mode"]["categories"] == list(CONTROL_MODES)
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert key in feats
    assert "assistron" not in info  # lerobot's DatasetInfo warns about unknown top-level keys
    marker = json.loads((root / "meta/assistron.json").read_text())
    assert marker["files_per_episode"] == 1 and marker["first_verified_episode"] == 0
    # the video really is H.264 with one frame per step
    import av

    with av.open(str(root / f"videos/{EXTERIOR_KEY}/chunk-000/file-001.mp4")) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.average_rate == 15
        assert sum(1 for _ in c.decode(stream)) == episode_length(1)

    reader = EpisodeReader(root)
    assert reader.num_episodes == 2
    assert reader.num_frames == info["total_frames"]
    assert reader.tasks == ["open the drawer 0", "open the drawer 1"]
    assert [e.length for e in reader.episodes] == [episode_length(0), episode_length(1)]
    assert reader.episodes[1].from_index == episode_length(0)
    for ep in range(2):
        check_episode(reader, ep)
    one = load_episode(root, 1, keys=["action"])
    assert set(one.frames) == {"action", "frame_index"}


def test_data_parquet_schema_matches_upstream(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_episodes(root, range(1))
    schema = pq.read_schema(root / "data/chunk-000/file-000.parquet")
    state_type = schema.field("observation.state").type
    assert pa.types.is_fixed_size_list(state_type) and state_type.list_size == 8
    assert state_type.value_type == pa.float32()
    assert str(schema.field("gripper_state").type) == "float"
    assert str(schema.field("index").type) == "int64"
    assert str(schema.field("phase").type) == "string"
    assert EXTERIOR_KEY not in schema.names
    row = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()[0]
    assert row["tasks"] == ["open the drawer 0"]
    assert row["dataset_from_index"] == 0 and row["dataset_to_index"] == episode_length(0)
    assert row[f"videos/{WRIST_KEY}/from_timestamp"] == 0.0
    assert row[f"videos/{WRIST_KEY}/to_timestamp"] == pytest.approx(episode_length(0) / 15)
    assert len(row["stats/action/q99"]) == 8
    import pandas as pd  # installed with statsmodels (pinned)

    tasks = pd.read_parquet(root / "meta/tasks.parquet")  # upstream reads it this way
    assert list(tasks.index) == ["open the drawer 0"]
    assert int(tasks.loc["open the drawer 0", "task_index"]) == 0


def test_iter_frames_streams_same_frames(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_episodes(root, range(2))
    reader = EpisodeReader(root)
    frames = list(reader.iter_frames(keys=["action", EXTERIOR_KEY]))
    assert len(frames) == reader.num_frames
    assert {"action", EXTERIOR_KEY, "episode_index", "frame_index", "task"} <= set(frames[0])
    assert "observation.state" not in frames[0]
    ep1 = reader.load_episode(1)
    tail = frames[episode_length(0) :]
    np.testing.assert_array_equal(np.stack([f["action"] for f in tail]), ep1["action"])
    np.testing.assert_array_equal(np.stack([f[EXTERIOR_KEY] for f in tail]), ep1[EXTERIOR_KEY])
    assert tail[0]["task"] == "open the drawer 1" and tail[-1]["frame_index"] == len(ep1) - 1
    only0 = list(reader.iter_frames(keys=["gripper_state"], episodes=[0]))
    assert len(only0) == episode_length(0)


# ----------------------------------------------------------------------------- validation


def _bad(key: str, value: object) -> dict:
    frame = make_frame(0, 1)
    if value is KeyError:
        del frame[key]
    else:
        frame[key] = value
    return frame


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("observation.state", np.zeros(7, np.float32), "shape"),
        ("observation.state", np.zeros((8, 1), np.float32), "shape"),
        ("action", np.array(["a"] * 8), "dtype"),
        ("action", np.array([np.nan] + [0.0] * 7, np.float32), "NaN"),
        ("action", np.array([np.inf] + [0.0] * 7), "NaN or Inf"),
        ("observation.state", np.full(8, 1e300), "overflow"),
        ("gripper_state", float("nan"), "NaN"),
        ("p_it", None, "dtype"),
        (EXTERIOR_KEY, np.zeros((224, 224, 3), np.float32), "uint8"),
        (EXTERIOR_KEY, np.zeros((112, 224, 3), np.uint8), "shape"),
        (WRIST_KEY, KeyError, "missing"),
        ("action", KeyError, "missing"),
        ("control_mode", "TURBO", "not in"),
        ("control_mode", 7, "not in"),
        ("control_mode", 1.5, "dtype"),
        ("phase", 3, "str"),
    ],
)
def test_invalid_frames_raise_naming_key(
    tmp_path: Path, key: str, value: object, match: str
) -> None:
    with EpisodeWriter(tmp_path / "ds", features=FEATURES, video=VIDEO) as w:
        w.add_frame(make_frame(0, 0))
        with pytest.raises(ValueError, match=match) as err:
            w.add_frame(_bad(key, value))
        assert repr(key) in str(err.value)
        assert w.num_buffered_frames == 1  # the bad frame left nothing behind
        w.add_frame(make_frame(0, 1))
        assert w.save_episode("t") == 0
    reader = EpisodeReader(tmp_path / "ds")
    assert reader.episodes[0].length == 2
    np.testing.assert_array_equal(
        reader.load_episode(0, keys=["action"])["action"][1], make_frame(0, 1)["action"]
    )


def test_unknown_key_and_bad_calls(tmp_path: Path) -> None:
    with EpisodeWriter(tmp_path / "ds", features=FEATURES, video=VIDEO) as w:
        with pytest.raises(ValueError, match="'velocity'"):
            w.add_frame({**make_frame(0, 0), "velocity": 1.0})
        with pytest.raises(ValueError, match="no frames"):
            w.save_episode("t")
        w.add_frame(make_frame(0, 0))
        with pytest.raises(ValueError, match="extras"):
            w.save_episode("t", extras={"bad": object()})
        with pytest.raises(ValueError, match="task"):
            w.save_episode("")
        assert w.save_episode("t") == 0  # still recordable after refused saves
    with pytest.raises(ValueError, match="reserved"):
        EpisodeWriter(tmp_path / "other", features={"index": Feature("int64", (1,))})
    with pytest.raises(ValueError, match="even"):
        Feature("video", (223, 224, 3))


def test_control_mode_accepts_codes_and_enums(tmp_path: Path) -> None:
    import enum

    Mode = enum.Enum("Mode", list(CONTROL_MODES))
    with EpisodeWriter(tmp_path / "ds", features=FEATURES, video=VIDEO) as w:
        for mode in (Mode.VOICE, 3, np.int64(4), "AUTO"):
            w.add_frame({**make_frame(0, 0), "control_mode": mode})
        w.save_episode("t")
    codes = load_episode(tmp_path / "ds", 0, keys=["control_mode"])["control_mode"]
    np.testing.assert_array_equal(codes, [2, 3, 4, 0])


# ----------------------------------------------------------------------------- append & stats


def test_append_continues_numbering(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_episodes(root, range(2))
    with pytest.raises(ValueError, match="fps"):
        EpisodeWriter(root, fps=30)
    with pytest.raises(ValueError, match="features differ"):
        EpisodeWriter(root, features=default_features())
    with EpisodeWriter(root) as w:  # features come from meta/info.json
        assert w.num_episodes == 2 and w.total_frames == episode_length(0) + episode_length(1)
        for t in range(episode_length(2)):
            w.add_frame(make_frame(2, t))
        assert w.save_episode("open the drawer 0", extras={"seed": 2}) == 2
        for t in range(4):
            w.add_frame(make_frame(3, t))
        assert w.save_episode("put the grape in the drawer") == 3
    reader = EpisodeReader(root)
    assert reader.num_episodes == 4
    assert reader.tasks == ["open the drawer 0", "open the drawer 1", "put the grape in the drawer"]
    assert [e.task_index for e in reader.episodes] == [0, 1, 0, 2]
    for ep in range(3):
        check_episode(reader, ep)
    idx = np.concatenate([reader.load_episode(e, keys=["index"])["index"] for e in range(4)])
    np.testing.assert_array_equal(idx, np.arange(reader.num_frames))
    info = json.loads((root / "meta/info.json").read_text())
    assert info["total_episodes"] == 4 and info["total_frames"] == reader.num_frames


def test_stats_match_numpy_over_all_frames(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_episodes(root, range(2))
    write_episodes(root, range(2, 3))  # appended episodes are included in stats.json
    frames = [make_frame(ep, t) for ep in range(3) for t in range(episode_length(ep))]
    stats = EpisodeReader(root).stats
    for key in ("observation.state", "action"):
        x = np.stack([f[key] for f in frames]).astype(np.float64)
        st = stats[key]
        assert st["mean"].shape == (8,)
        np.testing.assert_allclose(st["mean"], x.mean(0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(st["std"], x.std(0), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(st["min"], x.min(0))
        np.testing.assert_array_equal(st["max"], x.max(0))
        np.testing.assert_allclose(st["q01"], np.quantile(x, 0.01, axis=0), rtol=1e-12)
        np.testing.assert_allclose(st["q99"], np.quantile(x, 0.99, axis=0), rtol=1e-12)
        assert np.all(st["q01"] < st["q50"]) and np.all(st["q50"] < st["q99"])
        assert st["count"].tolist() == [len(frames)]
    g = np.array([f["gripper_state"] for f in frames])
    np.testing.assert_allclose(stats["gripper_state"]["mean"], [g.mean()])
    img = np.stack([f[EXTERIOR_KEY] for f in frames]).astype(np.float64) / 255.0
    st = stats[EXTERIOR_KEY]
    assert st["mean"].shape == (3, 1, 1)
    np.testing.assert_allclose(st["mean"].ravel(), img.mean(axis=(0, 1, 2)), rtol=1e-9)
    np.testing.assert_allclose(st["std"].ravel(), img.std(axis=(0, 1, 2)), rtol=1e-10)
    np.testing.assert_array_equal(st["min"].ravel(), img.min(axis=(0, 1, 2)))
    np.testing.assert_array_equal(st["max"].ravel(), img.max(axis=(0, 1, 2)))
    q99 = np.quantile(img.reshape(-1, 3), 0.99, axis=0, method="inverted_cdf")
    np.testing.assert_allclose(st["q99"].ravel(), q99)
    assert "phase" not in stats  # strings have no stats


# ----------------------------------------------------------------------------- crash safety


def _spawn(script: str, root: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(SRC), "OMP_NUM_THREADS": "1"}
    code = FRAMES_SRC + textwrap.dedent(script)
    return subprocess.Popen(
        [sys.executable, "-c", code, str(root)], stdout=subprocess.PIPE, text=True, env=env
    )


def _wait_for(proc: subprocess.Popen[str], line: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = proc.stdout.readline() if proc.stdout else ""
        if out.strip() == line:
            return
        if out == "" and proc.poll() is not None:
            raise AssertionError(f"child exited ({proc.returncode}) before {line!r}")
    proc.kill()
    raise AssertionError(f"timed out waiting for {line!r}")


def test_sigkill_mid_episode_keeps_completed_episodes(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    proc = _spawn(
        """
        import sys, time
        from assistron.recording import EpisodeWriter
        w = EpisodeWriter(sys.argv[1], features=FEATURES, video=VIDEO)
        for ep in range(3):
            for t in range(episode_length(ep) if ep < 2 else 60):
                w.add_frame(make_frame(ep, t))
                if ep == 2 and t == 50:  # past x264's lookahead: temp videos hold packets
                    print("MIDWAY", flush=True)
                    time.sleep(120)
            w.save_episode(f"open the drawer {ep % 2}", extras={"seed": ep})
        """,
        root,
    )
    try:
        _wait_for(proc, "MIDWAY")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    leftovers = [p.name for p in root.rglob("*.tmp-*")]
    assert len(leftovers) == 2 and all(n.startswith("file-002.mp4.tmp-") for n in leftovers)

    reader = EpisodeReader(root)
    assert reader.num_episodes == 2
    for ep in range(2):
        check_episode(reader, ep)
    assert sum(1 for _ in reader.iter_frames(keys=["action"])) == reader.num_frames

    # a new writer cleans the temp files, and episode 2 can be recorded again
    with EpisodeWriter(root) as w:
        assert not list(root.rglob("*.tmp-*"))
        for t in range(episode_length(2)):
            w.add_frame(make_frame(2, t))
        assert w.save_episode("open the drawer 0", extras={"seed": 2}) == 2
    check_episode(EpisodeReader(root), 2)


def test_sigkill_at_random_moment_while_saving(tmp_path: Path) -> None:
    """Kill a recorder that saves tiny episodes back to back: every visible episode is whole."""
    root = tmp_path / "ds"
    proc = _spawn(
        """
        import sys
        from assistron.recording import EpisodeWriter
        w = EpisodeWriter(sys.argv[1], features=FEATURES, video=VIDEO)
        for ep in range(10_000):
            for t in range(2):
                w.add_frame(make_frame(0, t))
            w.save_episode("loop", extras={"seed": ep})
            print(f"SAVED {ep}", flush=True)
        """,
        root,
    )
    try:
        _wait_for(proc, "SAVED 2")
        time.sleep(float(np.random.default_rng().uniform(0.0, 0.3)))
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    reader = EpisodeReader(root)
    assert reader.num_episodes >= 3
    for info in reader.episodes:
        ep = reader.load_episode(info.index)
        assert len(ep) == 2 and ep.extras == {"seed": info.index}
        np.testing.assert_array_equal(ep["action"][1], make_frame(0, 1)["action"])
        assert ep[EXTERIOR_KEY].shape == (2, 224, 224, 3)
    with EpisodeWriter(root) as w:  # reopening repairs info.json if it lagged behind
        assert w.num_episodes == reader.num_episodes
    info = json.loads((root / "meta/info.json").read_text())
    assert info["total_episodes"] == reader.num_episodes


@pytest.mark.parametrize("fail_at", [1, 2, 3, 4])
def test_failure_inside_save_leaves_previous_episodes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fail_at: int
) -> None:
    """An error at each os.replace of the commit sequence (data, 2 videos, episode row)."""
    root = tmp_path / "ds"
    write_episodes(root, range(1))
    real_replace = os.replace
    calls = {"n": 0}

    def flaky_replace(src: object, dst: object) -> None:
        if str(dst).endswith((".parquet", ".mp4")) and "tasks" not in str(dst):
            calls["n"] += 1
            if calls["n"] == fail_at:
                raise OSError("simulated crash")
        real_replace(src, dst)

    w = EpisodeWriter(root)
    for t in range(episode_length(1)):
        w.add_frame(make_frame(1, t))
    monkeypatch.setattr(os, "replace", flaky_replace)
    with pytest.raises(OSError, match="simulated"):
        w.save_episode("open the drawer 1", extras={"seed": 1})
    monkeypatch.setattr(os, "replace", real_replace)
    w._lock_fh.close()  # simulate the dead process releasing its lock

    reader = EpisodeReader(root)
    assert reader.num_episodes == 1
    check_episode(reader, 0)
    write_episodes(root, range(1, 2))  # orphans of the failed save are overwritten
    reader = EpisodeReader(root)
    assert reader.num_episodes == 2
    check_episode(reader, 1)


def test_single_writer_lock_and_discard(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    w = EpisodeWriter(root, features=FEATURES, video=VIDEO)
    with pytest.raises(RuntimeError, match="already open"):
        EpisodeWriter(root)
    for t in range(50):
        w.add_frame(make_frame(0, t))
    assert len(list(root.rglob("*.tmp-*"))) == 2  # videos being encoded under temp names
    w.discard_episode()
    assert not list(root.rglob("*.tmp-*"))
    w.add_frame(make_frame(0, 0))
    with pytest.warns(UserWarning, match="discarding 1 unsaved"):
        w.close()
    assert not list(root.rglob("*.tmp-*"))
    with pytest.raises(RuntimeError, match="closed"):
        w.add_frame(make_frame(0, 0))
    assert EpisodeReader(root).num_episodes == 0
    EpisodeWriter(root).close()  # lock released


def test_reader_rejects_non_v3(tmp_path: Path) -> None:
    write_episodes(tmp_path / "ds", range(1))
    info_path = tmp_path / "ds/meta/info.json"
    info = json.loads(info_path.read_text())
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    with pytest.raises(ValueError, match=r"v3\.0"):
        EpisodeReader(tmp_path / "ds")
    with pytest.raises(FileNotFoundError):
        EpisodeReader(tmp_path / "missing")


def test_video_keys_turn_image_features_into_videos(tmp_path: Path) -> None:
    feats = {
        "cam": Feature("image", (64, 96, 3)),
        "observation.state": Feature("float32", (2,)),
    }
    with pytest.raises(ValueError, match="'cam'"):
        EpisodeWriter(tmp_path / "a", features=feats)
    with pytest.raises(ValueError, match=r"'observation\.state'"):
        EpisodeWriter(tmp_path / "b", features=feats, video_keys=["cam", "observation.state"])
    img = np.tile(np.linspace(0, 255, 96, dtype=np.uint8)[None, :, None], (64, 1, 3))
    with EpisodeWriter(tmp_path / "c", features=feats, video_keys=["cam"], video=VIDEO) as w:
        assert w.video_keys == ["cam"]
        for t in range(3):
            w.add_frame({"cam": img, "observation.state": [t, -t]})
        w.save_episode("t")
    ep = load_episode(tmp_path / "c", 0)
    assert ep["cam"].shape == (3, 64, 96, 3)
    assert np.abs(ep["cam"].astype(float) - img).mean() < 3.0
    np.testing.assert_array_equal(ep["observation.state"], [[0, 0], [1, -1], [2, -2]])


@pytest.mark.parametrize("codec", ["libx264", "libsvtav1", "mpeg4"])
def test_other_encoders(tmp_path: Path, codec: str) -> None:
    import av

    assert codec in av.codecs_available, f"{codec} missing from the pinned PyAV's ffmpeg"
    cfg = VideoConfig(codec=codec, crf=30, threads=1)
    frames = [make_frame(0, t)[EXTERIOR_KEY] for t in range(6)]
    with EpisodeWriter(
        tmp_path / "ds", features={"cam": Feature("video", (224, 224, 3))}, video=cfg
    ) as w:
        for f in frames:
            w.add_frame({"cam": f})
        w.save_episode("t")
    reader = EpisodeReader(tmp_path / "ds")
    video = reader.load_episode(0)["cam"]
    assert video.shape == (6, 224, 224, 3)
    assert np.abs(video.astype(float) - np.stack(frames)).mean() < 4.0
    assert reader.marker["video"]["codec"] == codec
    names = {"libx264": "h264", "libsvtav1": "av1", "mpeg4": "mpeg4"}
    assert reader.info["features"]["cam"]["info"]["video.codec"] == names[codec]
