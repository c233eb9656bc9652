"""Labels from gripper-state changes (2 s before a change is positive) and the episode split."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.detector.labels import (
    CLOSE,
    NONE,
    OPEN,
    LabelConfig,
    gripper_states,
    label_episode,
    split_episodes,
    window_frames,
)


def step(n: int, changes: dict[int, float], start: float = 0.0) -> np.ndarray:
    g = np.full(n, start)
    for t, v in sorted(changes.items()):
        g[t:] = v
    return g


@pytest.mark.parametrize(("fps", "frames"), [(15, 30), (30, 60), (10, 20), (7.5, 15)])
def test_window_length_follows_fps(fps: float, frames: int) -> None:
    assert window_frames(fps) == frames
    n = 200
    lab = label_episode(step(n, {150: 1.0}), fps)
    assert lab.window_frames == frames
    assert lab.num_positive == frames
    assert np.array_equal(np.flatnonzero(lab.positive), np.arange(150 - frames, 150))
    assert lab.changes == [(150, CLOSE)]


def test_both_transition_types_and_gripper_state() -> None:
    g = step(200, {50: 1.0, 120: 0.0})
    lab = label_episode(g, 15)
    assert lab.changes == [(50, CLOSE), (120, OPEN)]
    assert np.array_equal(np.flatnonzero(lab.anticipates == CLOSE), np.arange(20, 50))
    assert np.array_equal(np.flatnonzero(lab.anticipates == OPEN), np.arange(90, 120))
    assert np.all(lab.anticipates[~lab.positive] == NONE)
    assert lab.gripper_open[:50].all() and not lab.gripper_open[50:120].any()
    assert lab.gripper_open[120:].all()
    # a positive frame anticipates the change out of its own state: routing is consistent
    assert np.all(lab.gripper_open[lab.anticipates == CLOSE])
    assert not np.any(lab.gripper_open[lab.anticipates == OPEN])


@pytest.mark.parametrize("value", [0.0, 1.0, 0.3])
def test_no_change_means_all_negative(value: float) -> None:
    lab = label_episode(np.full(90, value), 15)
    assert lab.num_positive == 0 and lab.num_negative == 90 and lab.changes == []
    assert lab.gripper_open.all() == (value < 0.5)


def test_hysteresis_ignores_jitter_around_threshold() -> None:
    g = 0.5 + 0.03 * np.sign(np.sin(np.arange(100)))  # 0.47 / 0.53 flicker
    g[0] = 0.0
    assert label_episode(g, 15).changes == []
    assert len(label_episode(g, 15, LabelConfig(hysteresis=0.0)).changes) > 5
    # a real ramp through the band is one change, at the frame that leaves the band
    ramp = np.r_[np.zeros(40), np.linspace(0, 1, 11), np.ones(40)]
    ((c, kind),) = label_episode(ramp, 15).changes
    assert kind == CLOSE and ramp[c] > 0.55 and ramp[c - 1] <= 0.55


def test_window_clipped_at_previous_change() -> None:
    g = step(120, {50: 1.0, 60: 0.0})  # release 10 frames after the grasp
    lab = label_episode(g, 15)
    assert np.array_equal(np.flatnonzero(lab.anticipates == OPEN), np.arange(50, 60))
    assert np.array_equal(np.flatnonzero(lab.anticipates == CLOSE), np.arange(20, 50))


def test_gripper_states_bad_input() -> None:
    with pytest.raises(ValueError, match="1-D"):
        gripper_states(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        gripper_states(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="fps"):
        label_episode(np.zeros(5), 0)


def test_split_by_episode_is_seeded_and_disjoint() -> None:
    tr, te = split_episodes(20, 0.25, seed=3)
    assert len(te) == 5 and len(tr) == 15
    assert set(tr).isdisjoint(te) and set(tr) | set(te) == set(range(20))
    assert split_episodes(20, 0.25, seed=3) == (tr, te)
    assert split_episodes(20, 0.25, seed=4) != (tr, te)
    tr2, te2 = split_episodes([10, 11, 12], 0.1)
    assert len(te2) == 1 and set(tr2) | set(te2) == {10, 11, 12}
    with pytest.raises(ValueError, match="at least 2 episodes"):
        split_episodes(1)


def test_split_by_group_keeps_groups_together() -> None:
    groups = [i // 3 for i in range(12)]  # e.g. three sub-task episodes per scene seed
    tr, te = split_episodes(12, 0.25, seed=0, groups=groups)
    assert {groups[i] for i in tr}.isdisjoint({groups[i] for i in te})
    assert len(te) == 3 and set(tr) | set(te) == set(range(12))
    with pytest.raises(ValueError, match="one group"):
        split_episodes(3, groups=[0, 0, 0])
