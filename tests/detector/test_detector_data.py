"""Episode protocol, recording adapter and the wrist-frame dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from assistron.detector.data import (
    WristFrameDataset,
    from_recording,
    load_recorded_episodes,
    validate_episode,
)
from assistron.detector.labels import label_episode, split_episodes


def test_dataset_counts_and_subsets(tiny_episodes: list[dict[str, Any]]) -> None:
    full = WristFrameDataset(tiny_episodes, 32, "all")
    close = WristFrameDataset(tiny_episodes, 32, "close")
    open_ = WristFrameDataset(tiny_episodes, 32, "open")
    c = full.counts()
    assert c["frames"] == sum(len(e["gripper"]) for e in tiny_episodes)
    assert c["frames"] == c["positives"] + c["negatives"] == len(close) + len(open_)
    expected_pos = sum(label_episode(e["gripper"], e["fps"]).num_positive for e in tiny_episodes)
    assert c["positives"] == expected_pos > 0
    assert close.gripper_open.all() and not open_.gripper_open.any()
    assert close.counts()["positives"] == c["positives_close"]
    assert open_.counts()["positives"] == c["positives_open"]
    img, y = full[0]
    assert img.shape == (3, 32, 32) and img.dtype == torch.uint8 and y in (0, 1)


def test_dataset_of_split_holds_only_its_episodes(tiny_episodes: list[dict[str, Any]]) -> None:
    tr, te = split_episodes(len(tiny_episodes), 0.34, seed=1)
    ds = WristFrameDataset([tiny_episodes[i] for i in te], 32, episode_ids=te)
    assert set(ds.episode.tolist()) == set(te) and set(te).isdisjoint(tr)


def test_dataset_bad_input(tiny_episodes: list[dict[str, Any]]) -> None:
    with pytest.raises(ValueError, match="no episodes"):
        WristFrameDataset([], 32)
    still = {"wrist": np.zeros((20, 16, 16, 3), np.uint8), "gripper": np.zeros(20), "fps": 15}
    with pytest.raises(ValueError, match="dataset is empty"):
        WristFrameDataset([still], 32, "open")
    ds = WristFrameDataset([still], 32, "close")
    with pytest.raises(ValueError, match=r"no positive frames.*grasp and release"):
        ds.require_positives()
    with pytest.raises(ValueError, match="subset"):
        WristFrameDataset([still], 32, "both")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"wrist": np.zeros((5, 8, 8, 3), np.float32)}, "uint8"),
        ({"wrist": np.zeros((5, 8, 8), np.uint8)}, r"\(T, H, W, 3\)"),
        ({"gripper": np.zeros(4)}, "5 wrist frames but 4"),
        ({"gripper": np.full(5, 80.0)}, r"\[0, 1\]"),
        ({"fps": 0}, "fps"),
    ],
)
def test_validate_episode_errors(change: dict[str, Any], match: str) -> None:
    ep = {"wrist": np.zeros((5, 8, 8, 3), np.uint8), "gripper": np.zeros(5), "fps": 15, **change}
    with pytest.raises(ValueError, match=match):
        validate_episode(ep)
    with pytest.raises(ValueError, match="no 'fps'"):
        validate_episode({"wrist": ep["wrist"], "gripper": ep["gripper"]})


def test_from_recording_lerobot_keys() -> None:
    t = 12
    state = np.zeros((t, 8), np.float32)
    state[6:, -1] = 1.0
    rec = {
        "observation.images.wrist": np.zeros((t, 3, 24, 20), np.uint8),  # channel-first
        "observation.state": state,
        "fps": 15,
    }
    ep = from_recording(rec)
    assert ep["wrist"].shape == (t, 24, 20, 3)
    np.testing.assert_array_equal(ep["gripper"], state[:, -1])
    assert ep["fps"] == 15.0
    small = from_recording(rec, image_size=16)
    assert small["wrist"].shape == (t, 16, 16, 3)
    rec2 = {**rec, "gripper_state": np.ones(t, np.float32)}
    assert from_recording(rec2)["gripper"].min() == 1.0  # gripper key preferred over state
    with pytest.raises(ValueError, match="no wrist images"):
        from_recording({"observation.state": state, "fps": 15})
    with pytest.raises(ValueError, match="no 'fps'"):
        from_recording({k: v for k, v in rec.items() if k != "fps"})


def test_load_recorded_episodes_missing_root(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="record episodes first"):
        load_recorded_episodes(tmp_path / "nothing")


def _write_recording(root: Path, closed_value: float, t: int = 16) -> Any:
    from assistron import recording as rec

    feats = rec.default_features(image_shape=(32, 32, 3))
    rng = np.random.default_rng(0)
    with rec.EpisodeWriter(root, fps=15, features=feats) as w:
        for i in range(t):
            g = closed_value if i >= 8 else 0.0
            frame = {
                k: np.zeros(f.shape, np.float32) for k, f in feats.items() if f.dtype == "float32"
            }
            frame["action"][-1] = 1.0 if i >= 7 else 0.0  # commanded gripper leads by a step
            frame.update(
                {
                    rec.WRIST_KEY: rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
                    rec.EXTERIOR_KEY: np.zeros((32, 32, 3), np.uint8),
                    "gripper_state": np.array([g], np.float32),
                    "control_mode": 0,
                }
            )
            w.add_frame(frame)
        w.save_episode("test", extras={"seed": 7})
    return rec


def test_load_from_sim_recording(tmp_path: Path) -> None:
    """Round trip through assistron.recording when that module is present."""
    _write_recording(tmp_path / "rec", 1.0)
    (ep,) = load_recorded_episodes(tmp_path / "rec")
    assert ep["wrist"].shape == (16, 32, 32, 3) and ep["fps"] == 15.0
    assert ep["extras"] == {"seed": 7} and ep["task"] == "test"
    assert label_episode(ep["gripper"], ep["fps"]).changes == [(8, 1)]


def test_partial_closure_warns_and_action_key_labels(tmp_path: Path) -> None:
    _write_recording(tmp_path / "rec", 0.15)  # a large object blocks the fingers
    with pytest.warns(UserWarning, match="gripper-key action"):
        (ep,) = load_recorded_episodes(tmp_path / "rec")
    assert label_episode(ep["gripper"], ep["fps"]).changes == []
    (ep,) = load_recorded_episodes(tmp_path / "rec", gripper_key="action")
    assert label_episode(ep["gripper"], ep["fps"]).changes == [(7, 1)]


def test_frame_stride_subsamples(tiny_episodes: list[dict[str, Any]]) -> None:
    full = WristFrameDataset(tiny_episodes, 32)
    thin = WristFrameDataset(tiny_episodes, 32, frame_stride=3)
    assert len(thin) == sum((len(e["gripper"]) + 2) // 3 for e in tiny_episodes)
    assert torch.all(thin.frame % 3 == 0) and len(thin) < len(full)
    with pytest.raises(ValueError, match="frame_stride"):
        WristFrameDataset(tiny_episodes, 32, frame_stride=0)


def test_label_counts_match_dataset(tiny_episodes: list[dict[str, Any]]) -> None:
    from assistron.detector.data import label_counts

    c = label_counts(tiny_episodes)
    d = WristFrameDataset(tiny_episodes, 32).counts()
    assert all(c[k] == d[k] for k in d)
    assert c["gripper_changes"] > 0
