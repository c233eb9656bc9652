"""Reading LeRobot-v3 recordings of assistron.recording, and the `policy` CLI on them."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from assistron.policies.training import cli
from assistron.policies.training.data import read_episodes, synthetic_episodes
from policies.training.recording_helpers import write_recording


@pytest.fixture()
def recording(tmp_path):
    episodes = synthetic_episodes(4, 12, image_hw=(32, 32))
    write_recording(tmp_path / "rec", episodes)
    return tmp_path / "rec", episodes


def test_read_episodes_round_trip(recording):
    root, episodes = recording
    got = read_episodes(root)
    assert [e.task for e in got] == [e.task for e in episodes]
    for a, b in zip(got, episodes, strict=True):
        np.testing.assert_array_equal(a.action, b.action)
        np.testing.assert_array_equal(a.state, b.state)
        assert a.images["exterior"].shape == b.images["exterior"].shape
        # H.264 is lossy; the frames must still be close
        diff = np.abs(a.images["exterior"].astype(int) - b.images["exterior"].astype(int))
        assert diff.mean() < 12
    small = read_episodes(root, image_size=16, tasks=[episodes[0].task])
    assert all(e.task == episodes[0].task for e in small)
    assert small[0].images["wrist"].shape[1:] == (16, 16, 3) and small[0].source_hw == (32, 32)


def test_read_episodes_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="record expert demonstrations"):
        read_episodes(tmp_path / "missing")


def _parser():
    parser = argparse.ArgumentParser(prog="assistron")
    cli.register(parser.add_subparsers(dest="command"))
    return parser


def test_cli_train_then_resume(recording, tmp_path, capsys):
    root, _ = recording
    out = tmp_path / "run"
    argv = [
        "policy",
        "train",
        "--data",
        str(root),
        "--out",
        str(out),
        "--steps",
        "3",
        "--batch-size",
        "8",
        "--image-size",
        "32",
        "--width",
        "32",
        "--depth",
        "1",
        "--threads",
        "1",
        "--save-every",
        "2",
        "--warmup-steps",
        "1",
        "--export",
        str(tmp_path / "export.pt"),
    ]
    args = _parser().parse_args(argv)
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 3 and (out / "last.pt").exists()
    assert (tmp_path / "export.pt").exists()
    args = _parser().parse_args([*argv[:7], "5", *argv[8:]])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 5


def test_cli_errors(tmp_path):
    args = _parser().parse_args(["policy", "train", "--data", str(tmp_path / "none")])
    with pytest.raises(FileNotFoundError, match="record expert demonstrations"):
        args.func(args)
    args = _parser().parse_args(["policy", "eval", "--checkpoint", str(tmp_path / "x.pt")])
    with pytest.raises(FileNotFoundError, match="assistron policy train"):
        args.func(args)
    with pytest.raises(SystemExit):
        _parser().parse_args(["policy", "eval", "--seeds", "a-b"])
