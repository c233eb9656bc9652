"""Upstream LeRobot (0.7.1) reads every episode our recorders write, and we read what it writes.

The three recorders are run for real (``assistron sim expert``, ``assistron policy record``'s
``record_expert_demos``, and ``assistron run``'s writer fed by a real loop); what each one
passed to ``EpisodeWriter.add_frame`` is captured on the way in and compared with what
``lerobot.datasets.lerobot_dataset.LeRobotDataset`` returns, frame by frame. Offline: the
datasets are opened from a local ``root`` (no hub), with the ``pyav`` video backend
(torchcodec 0.17 cannot load its FFmpeg libraries on this machine).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

os.environ["HF_HUB_OFFLINE"] = "1"  # never reach the hub, even on a failed local load
os.environ["HF_DATASETS_OFFLINE"] = "1"

import numpy as np
import pytest
import torch

from assistron import recording
from assistron.recording.schema import INDEX_KEYS, _validate
from assistron.sim.robot import SimRobot

torch.set_num_threads(1)


class Spy:
    """Records the frames and tasks the real recorders hand to ``EpisodeWriter`` (the writer
    itself runs unchanged)."""

    def __init__(self) -> None:
        self.buffer: list[dict] = []
        self.saved: list[tuple[str, list[dict], dict]] = []

    def install(self, mp: pytest.MonkeyPatch) -> None:
        add, save, discard = (
            recording.EpisodeWriter.add_frame,
            recording.EpisodeWriter.save_episode,
            recording.EpisodeWriter.discard_episode,
        )
        spy = self

        def add_frame(w, frame):
            add(w, frame)
            full = {}
            for k, ft in w.features.items():  # the writer's own conversion (defaults included)
                full[k] = _validate(k, ft, frame[k] if k in frame else ft.default)
            spy.buffer.append(full)

        def save_episode(w, task, extras=None):
            index = save(w, task, extras)
            spy.saved.append((task, spy.buffer, dict(extras or {})))
            spy.buffer = []
            return index

        def discard_episode(w):
            discard(w)
            spy.buffer = []

        mp.setattr(recording.EpisodeWriter, "add_frame", add_frame)
        mp.setattr(recording.EpisodeWriter, "save_episode", save_episode)
        mp.setattr(recording.EpisodeWriter, "discard_episode", discard_episode)


def _record_sim_expert(root: Path) -> None:
    import argparse

    from assistron.sim import cli

    p = argparse.ArgumentParser(prog="assistron")
    cli.register(p.add_subparsers(dest="command"))
    args = p.parse_args(
        [
            "sim",
            "expert",
            "--episodes",
            "2",
            "--out",
            str(root),
            "--size",
            "64",
            "--subtasks",
            "open_drawer,avocado_in_box",
            "--seed",
            "3",
            "--keep-failures",
        ]
    )
    assert args.func(args) == 0


def _record_policy_demos(root: Path) -> None:
    from assistron.policies.training.demos import record_expert_demos

    out = record_expert_demos(
        root, seeds=[4], subtasks=["open_drawer"], progress=False, image_size=64
    )
    assert out["saved"]["open_drawer"] == 1


def _record_run(root: Path) -> None:
    """``assistron run``'s writer and frame builder, fed by a real shared-autonomy loop."""
    from assistron.app import run
    from assistron.control.loop import LoopConfig, SharedAutonomyLoop
    from assistron.sim import scene
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.ik import IKConfig, TwistIK
    from assistron.teleop.mapping import axes_from_controls as pad
    from assistron.teleop.person import PersonInput
    from loop_helpers import ConstantDetector, GaussianChunkPolicy

    env = SceneRecoveryEnv(EnvConfig())
    ik = TwistIK(env.model, scene.ARM_JOINTS, IKConfig(site=scene.TCP_SITE), method="dls")
    frames = [pad()] * 3 + [pad(left=(0.0, 1.0))] * 10 + [pad(pressed=("a",))] * 5
    loop = SharedAutonomyLoop(
        SimRobot(env),
        GaussianChunkPolicy(reach=0.2),
        ConstantDetector(),
        PersonInput(ScriptedTeleop(frames)),
        ik,
        config=LoopConfig(),
        prompt="open the drawer",
    )
    loop.reset(seed=0)
    writer = run._episode_writer(root)
    try:
        for _ in range(24):
            obs = loop.obs
            images = run._frame_images(obs)  # rendered before the env steps on, as run.py does
            rec = loop.step()
            writer.add_frame(run._frame(obs, images, rec))
        writer.save_episode(task="open the drawer", extras={"seed": 0, "method": "assistron"})
    finally:
        writer.close()
        env.close()
    modes = {r.mode.value for r in loop.records}
    assert modes == {"auto", "assist"}


RECORDERS = {
    "sim_expert": _record_sim_expert,
    "policy_record": _record_policy_demos,
    "run": _record_run,
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> dict[str, tuple[Path, Spy]]:
    out = {}
    for name, record in RECORDERS.items():
        root = tmp_path_factory.mktemp(name) / "dataset"
        spy = Spy()
        with pytest.MonkeyPatch.context() as mp:
            spy.install(mp)
            record(root)
        assert spy.saved, name
        out[name] = (root, spy)
    return out


def _to_hwc_uint8(img: torch.Tensor) -> np.ndarray:
    assert img.dtype == torch.float32 and img.ndim == 3 and img.shape[0] == 3
    return (img.permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)


@pytest.mark.parametrize("name", list(RECORDERS))
def test_lerobot_loads_every_recorded_episode(recorded, name: str, caplog) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import DatasetInfo

    root, spy = recorded[name]
    ours = recording.EpisodeReader(root)
    info = json.loads((root / "meta/info.json").read_text())
    with caplog.at_level(logging.WARNING):
        DatasetInfo.from_dict(info)
        ds = LeRobotDataset(repo_id=f"local/{name}", root=root, video_backend="pyav")
    assert "Unknown fields" not in caplog.text  # info.json is exactly upstream's schema

    # metadata: fps, features, counts, episodes and tasks
    assert ds.fps == ours.fps == 15
    assert set(ds.features) == set(ours.features)
    for key, ft in ours.features.items():
        assert ds.features[key]["dtype"] == ft.dtype, key
        assert tuple(ds.features[key]["shape"]) == ft.shape, key
    lengths = [len(frames) for _, frames, _ in spy.saved]
    assert ds.num_episodes == ours.num_episodes == len(spy.saved)
    assert ds.num_frames == len(ds) == sum(lengths)
    assert list(ds.meta.episodes["length"]) == lengths
    assert list(ds.meta.episodes["episode_index"]) == list(range(len(lengths)))
    assert [t[0] for t in ds.meta.episodes["tasks"]] == [task for task, _, _ in spy.saved]
    assert list(ds.meta.tasks.index) == ours.tasks
    assert ds.meta.stats["action"]["mean"].shape == (8,)
    np.testing.assert_allclose(ds.meta.stats["action"]["mean"], ours.stats["action"]["mean"])

    # every frame: numbers exactly as recorded, video frames as decoded (H.264 tolerance)
    video_keys = ours.video_keys
    scalar_keys = [k for k in ours.features if k not in video_keys and k not in INDEX_KEYS]
    i = 0
    errs = []
    for ep, (task, frames, _) in enumerate(spy.saved):
        decoded = ours.load_episode(ep, keys=video_keys)
        for t, truth in enumerate(frames):
            item = ds[i]
            assert int(item["episode_index"]) == ep and int(item["frame_index"]) == t
            assert int(item["index"]) == i
            assert abs(float(item["timestamp"]) - t / 15) < 1e-6
            assert item["task"] == task
            assert ds.meta.tasks.index[int(item["task_index"])] == task
            for k in scalar_keys:
                got = item[k]
                if ours.features[k].dtype == "string":
                    assert got == truth[k], (k, t)
                else:
                    np.testing.assert_array_equal(
                        np.asarray(got).reshape(-1), np.asarray(truth[k]).reshape(-1)
                    )
            for k in video_keys:
                img = _to_hwc_uint8(item[k])
                assert img.shape == ours.features[k].shape
                # the same H.264 stream decoded by lerobot and by us: identical pixels
                np.testing.assert_array_equal(img, decoded[k][t])
                err = np.abs(img.astype(np.float64) - truth[k]).mean()
                assert err < 6.0, (name, k, ep, t, err)  # H.264 CRF 23, yuv420p
                errs.append(err)
            i += 1
    assert i == len(ds)
    assert np.mean(errs) < 4.0, np.mean(errs)  # measured 2.5 (224 px) to 3.3 (64 px)


def test_we_read_what_lerobots_writer_packs_into_shared_files(tmp_path: Path) -> None:
    """LeRobotDataset.create/add_frame/save_episode packs episodes into one data and one video
    file per camera; EpisodeReader finds each episode's rows and its video segment."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    feats = {
        "cam": {"dtype": "video", "shape": (32, 48, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (3,), "names": None},
        "flag": {"dtype": "bool", "shape": (1,), "names": None},
    }
    root = tmp_path / "upstream"
    ds = LeRobotDataset.create(
        "local/upstream",
        fps=15,
        features=feats,
        root=root,
        rgb_encoder=RGBEncoderConfig(vcodec="h264", g=2, crf=18),
        encoder_threads=1,
    )
    rng = np.random.default_rng(0)
    truth = []
    for ep, (n, task) in enumerate([(7, "stack"), (5, "wipe"), (9, "stack")]):
        eps = []
        for t in range(n):
            xx = np.linspace(0, 255, 48)[None, :, None] * np.ones((32, 1, 3))
            img = np.clip(xx * (0.3 + 0.1 * ep) + 4 * t, 0, 255).astype(np.uint8)
            frame = {
                "cam": img,
                "observation.state": rng.normal(size=3).astype(np.float32),
                "flag": np.array([t % 2 == 0]),
            }
            ds.add_frame({**frame, "task": task})
            eps.append(frame)
        ds.save_episode(parallel_encoding=False)
        truth.append((task, eps))
    ds.finalize()
    assert len(list((root / "data").rglob("*.parquet"))) == 1  # packed: one file for all

    reader = recording.EpisodeReader(root)
    assert reader.num_episodes == 3 and reader.num_frames == 21
    assert reader.tasks == ["stack", "wipe"]
    assert [e.task_index for e in reader.episodes] == [0, 1, 0]
    for ep, (task, frames) in enumerate(truth):
        got = reader.load_episode(ep)
        assert got.task == task and len(got) == len(frames)
        np.testing.assert_array_equal(
            got["observation.state"], np.stack([f["observation.state"] for f in frames])
        )
        np.testing.assert_array_equal(got["flag"], [bool(f["flag"][0]) for f in frames])
        np.testing.assert_array_equal(got["episode_index"], np.full(len(frames), ep))
        video = got["cam"].astype(np.float64)
        want = np.stack([f["cam"] for f in frames]).astype(np.float64)
        assert video.shape == want.shape
        assert np.abs(video - want).mean() < 3.0  # the episode's own segment of the file
    streamed = list(reader.iter_frames(keys=["cam"], episodes=[1]))
    assert len(streamed) == 5 and streamed[0]["task"] == "wipe"
    with pytest.raises(recording.RecordingError, match="not written by EpisodeWriter"):
        recording.EpisodeWriter(root, features=None)
