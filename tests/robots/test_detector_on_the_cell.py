"""The interaction detector trained and checked on a lab's own cell (paper: wrist frames of its
own robot, labelled from gripper changes): ``assistron run --robot franka:...`` records the
LeRobotDataset as in simulation, and ``assistron detector train`` / ``eval`` take it. Here the
cell is franky-sim with file-backed cameras; the gripper
closes twice, each time for 3.5 s, so both detectors get positives and negatives."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from assistron.recording import EpisodeReader
from robots.helpers import ASSISTRON, franka_run


def _record(out: Path, videos, script: Path, seed: int) -> None:
    cmd = franka_run(out, videos, script, 11, "--method", "direct", "--seed", str(seed))
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def test_a_recording_of_the_cell_trains_and_evaluates_the_detector(
    franky_sim, recorded_videos, tmp_path
):
    script = tmp_path / "grasps.json"
    grasps = [
        {"from": t, "to": t + 0.5, "pressed": [b]}
        for t, b in ((0.5, "a"), (4.0, "b"), (6.0, "a"), (9.5, "b"))
    ]
    script.write_text(json.dumps({"hz": 15, "segments": grasps}))
    out = tmp_path / "cell"
    for seed in (0, 1):  # two episodes: one for training, one held out
        _record(out, recorded_videos, script, seed)
    reader = EpisodeReader(out / "dataset")
    assert reader.num_episodes == 2
    ep = reader.load_episode(0)
    assert ep["observation.images.wrist"].shape == (165, 224, 224, 3)
    assert ep["observation.state"].shape == (165, 8)  # 7 measured joints + the gripper
    closing = ep["action"][:, 7]
    assert (closing > 0.5).any() and (closing < 0.5).any()
    weights, report = tmp_path / "detector.pt", tmp_path / "eval.json"
    common = [
        "--episodes",
        str(out / "dataset"),
        "--gripper-key",
        "action",
        "--threads",
        "1",
        "--no-progress",
        "--test-fraction",
        "0.5",
    ]
    train = subprocess.run(
        [
            ASSISTRON,
            "detector",
            "train",
            *common,
            "--epochs",
            "1",
            "--max-steps",
            "2",
            "--image-size",
            "64",
            "--batch-size",
            "8",
            "--out",
            str(weights),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert train.returncode == 0, train.stderr[-3000:]
    ev = subprocess.run(
        [
            ASSISTRON,
            "detector",
            "eval",
            *common,
            "--detector",
            str(weights),
            "--split",
            "test",
            "--report",
            str(report),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert ev.returncode == 0, ev.stderr[-3000:]
    result = json.loads(report.read_text())
    overall = result["overall"]
    assert (overall["n"] == 120 and result["episodes"] == [1]) or result["episodes"] == [0]
    # the labels came from the recorded gripper changes: 4 changes, 2 s before each positive
    assert 0 < overall["positives"] < overall["n"]
    assert 0.0 <= overall["accuracy"] <= 1.0 and result["close"]["n"] + result["open"]["n"] == 165
