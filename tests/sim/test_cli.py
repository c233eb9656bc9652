"""``assistron sim`` command group."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from PIL import Image

from assistron.sim import cli


def _parser():
    p = argparse.ArgumentParser(prog="assistron")
    cli.register(p.add_subparsers(dest="command"))
    return p


def test_render_writes_initial_and_goal_pngs(tmp_path):
    args = _parser().parse_args(
        ["sim", "render", "--seed", "2", "--out", str(tmp_path), "--size", "96"]
    )
    assert args.func(args) == 0
    for scene in ("initial", "goal"):
        for cam in ("exterior", "wrist"):
            img = np.array(Image.open(tmp_path / f"{scene}_{cam}.png"))
            assert img.shape == (96, 96, 3) and img.std() > 5
        assert np.array(Image.open(tmp_path / f"{scene}_overview.png")).shape == (480, 640, 3)
    a = np.array(Image.open(tmp_path / "initial_exterior.png"), float)
    b = np.array(Image.open(tmp_path / "goal_exterior.png"), float)
    assert np.abs(a - b).mean() > 1.0  # the goal scene looks different


def test_expert_records_dataset(tmp_path):
    from assistron.recording import load_episode

    args = _parser().parse_args(
        [
            "sim",
            "expert",
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "ds"),
            "--subtasks",
            "open_drawer",
            "--size",
            "64",
            "--seed",
            "3",
        ]
    )
    assert args.func(args) == 0
    ep = load_episode(tmp_path / "ds", 0)
    assert ep.task == "open the drawer"
    assert ep.extras["success"] is True


def test_bad_subtask_is_a_user_error(tmp_path):
    args = _parser().parse_args(["sim", "expert", "--out", str(tmp_path), "--subtasks", "fly"])
    with pytest.raises(ValueError, match="sub-task"):
        args.func(args)


def test_expert_sequence_chains_subtasks_in_one_scene(tmp_path):
    from assistron.recording import load_episode

    args = _parser().parse_args(
        [
            "sim",
            "expert",
            "--episodes",
            "2",
            "--out",
            str(tmp_path / "ds"),
            "--subtasks",
            "open_drawer,avocado_in_box",
            "--size",
            "32",
            "--sequence",
            "--seed",
            "5",
        ]
    )
    assert args.func(args) == 0
    first, second = load_episode(tmp_path / "ds", 0), load_episode(tmp_path / "ds", 1)
    assert (first.task, second.task) == ("open the drawer", "put the avocado in the box")
    assert first.extras["seed"] == second.extras["seed"] == 5  # the same scene, continued
