"""DAgger for the state prior (issue 22): training scenes only, expert labels from captured
states, and fine-tuning that keeps the prior's normalization."""

import pytest

from assistron.assembly.system import Models
from assistron.experiments import dagger as D
from assistron.experiments import start_states as SS
from assistron.experiments.harness import EpisodeSpec
from assistron.users.profiles import population


@pytest.fixture(scope="module")
def states():
    spec = EpisodeSpec("direct", population(3, seed=5000)[1], 5001, time_limit_s=25.0)
    _, states = SS.run_episode_capturing(spec, Models(), every_s=2.0)
    return states


def test_only_training_scenes(states):
    D.check_training_states(states)
    bad = [
        SS.StartState(**{**states[0].meta(), "scene_seed": 100, "done": ()}, state=states[0].state)
    ]
    with pytest.raises(ValueError, match="not training scenes"):
        D.check_training_states(bad)


def test_labels_are_expert_demonstrations_from_the_states(states, tmp_path):
    eps, counts = D.label_states(states[:3], max_steps=400, progress=False)
    assert counts["saved"] == len(eps) and sum(counts.values()) == 3
    assert eps, "the expert finished none of the sub-tasks from the users' states"
    e = eps[0]
    assert e.scenes == "dagger" and e.state.shape[1] == 8 and e.object_poses.shape[1:] == (5, 7)
    paths = D.write_labels(tmp_path / "labels", eps)
    from assistron.policies.training.state.demos import read_state_demos

    assert len(read_state_demos(tmp_path / "labels")) == len(eps) and paths


def test_finetune_keeps_the_normalization_and_resumes(states, tmp_path):
    from assistron.policies.state.policy import DEFAULT_CHECKPOINT, StatePriorPolicy

    eps, _ = D.label_states(states[:2], max_steps=400, progress=False)
    summary = D.finetune(DEFAULT_CHECKPOINT, eps * 4, tmp_path / "run", steps=2, batch_size=8)
    assert summary["steps"] == 2
    tuned = StatePriorPolicy.load(tmp_path / "run" / "last.pt")
    base = StatePriorPolicy.load()
    assert (tuned.processor.action_stats.q99 == base.processor.action_stats.q99).all()
    assert tuned.metadata["init_from"] == str(DEFAULT_CHECKPOINT)


def test_prior_states_follow_the_prior(states):
    from assistron.policies.registry import make_policy

    visited = D.prior_states(make_policy("state:"), states[:1], time_s=2.0, progress=False)
    assert 0 < len(visited) <= 2
    assert all(v.method == "prior" and v.source == states[0].key for v in visited)


def test_two_workers_label_as_one(states):
    import numpy as np

    one, c1 = D.label_states(states[:4], max_steps=400, progress=False)
    two, c2 = D.label_states(states[:4], max_steps=400, progress=False, workers=2)
    assert one and c1 == c2 and len(one) == len(two)
    for a, b in zip(one, two, strict=True):
        assert a.subtask == b.subtask and np.array_equal(a.action, b.action)
