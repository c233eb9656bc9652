"""Scripted-expert demonstrations are recorded as readable training episodes."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.policies.training.data import read_episodes
from assistron.policies.training.demos import record_expert_demos


def test_record_expert_demo_open_drawer(tmp_path):
    out = record_expert_demos(
        tmp_path / "demos", [1000], ("open_drawer",), progress=False, image_size=32
    )
    assert out["saved"] == {"open_drawer": 1}
    (ep,) = read_episodes(tmp_path / "demos")
    assert ep.task == "open the drawer" and ep.source_hw == (32, 32)
    assert ep.action.shape == (len(ep), 8) and ep.state.shape == (len(ep), 8)
    assert np.abs(ep.action[:, :7]).max() > 0.01  # the arm moves
    # frame k pairs the observation before step k with action k: the first state is the reset
    assert np.all(np.isfinite(ep.state)) and ep.images["exterior"].shape[1:] == (32, 32, 3)


def test_dart_noise_executes_noisy_actions_and_records_clean_labels(tmp_path, monkeypatch):
    from assistron.sim.env import SceneRecoveryEnv

    executed: list[np.ndarray] = []
    step = SceneRecoveryEnv.step

    def spy(self, action):
        executed.append(np.array(action, np.float32))
        return step(self, action)

    monkeypatch.setattr(SceneRecoveryEnv, "step", spy)
    out = record_expert_demos(
        tmp_path / "demos",
        [1000],
        ("open_drawer",),
        progress=False,
        image_size=32,
        randomization="broad",
        dart_noise=0.05,
        noise_seed=3,
    )
    assert out["saved"] == {"open_drawer": 1} and out["randomization"] == "broad"
    (ep,) = read_episodes(tmp_path / "demos")
    done = np.stack(executed[: len(ep)])
    noise = done[:, :7] - ep.action[:, :7]
    # the env ran label + N(0, 0.05^2) on the joints; the gripper command is not perturbed
    assert 0.04 < noise.std() < 0.06 and abs(noise.mean()) < 0.01
    np.testing.assert_array_equal(done[:, 7], ep.action[:, 7])


def test_scene_distributions_and_bad_arguments(tmp_path):
    from assistron.policies.training.demos import scene_distribution

    mixed = scene_distribution("mixed")
    assert [mixed(s) for s in (0, 1, 2, 3)] == ["dr", "broad", "broad", "dr"]
    assert scene_distribution("default")(7) == "default"
    with pytest.raises(ValueError, match="unknown randomization 'wide'; choose one of"):
        scene_distribution("wide")
    with pytest.raises(ValueError, match="dart_noise must be a finite value >= 0"):
        record_expert_demos(tmp_path, [0], ("open_drawer",), progress=False, dart_noise=-1.0)
    with pytest.raises(ValueError, match="unknown sub-task"):
        record_expert_demos(tmp_path, [0], ("open_door",), progress=False)
