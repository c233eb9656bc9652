"""Start states "from where people leave it": captured in the same episodes, restored
exactly, sampled by stratum, frozen and read back, and a prior scored from them."""

import dataclasses

import numpy as np
import pytest

from assistron.assembly.system import Models
from assistron.errors import DataError
from assistron.experiments import start_states as SS
from assistron.experiments.harness import EpisodeSpec, run_episode
from assistron.users.profiles import population


@pytest.fixture(scope="module")
def captured():
    spec = EpisodeSpec("direct", population(17, seed=100)[3], 103, time_limit_s=30.0)
    result, states = SS.run_episode_capturing(spec, Models(), every_s=1.0)
    return spec, result, states


def test_capture_runs_the_same_episode_as_the_harness(captured):
    spec, result, states = captured
    assert result.to_dict() == run_episode(spec, Models()).to_dict()
    assert len(states) > 20 and len({s.key for s in states}) == len(states)
    assert {s.subtask for s in states} >= {"open_drawer"}
    assert any(s.holding for s in states)  # the drawer handle in the fingers, pulling
    assert all(s.subtask not in s.done for s in states)


def test_the_capture_sweep_writes_run_sweeps_results_and_the_states(tmp_path, captured):
    spec, result, states = captured
    rows = SS.run_capture_sweep([spec], Models(), tmp_path, workers=1, progress=False)
    assert rows == [result.to_dict()]
    back = SS.read_states(SS.states_path(tmp_path, spec.key))
    assert [s.meta() for s in back] == [s.meta() for s in states]
    assert all(np.array_equal(a.state, b.state) for a, b in zip(back, states, strict=True))
    SS.states_path(tmp_path, spec.key).unlink()  # a result without its states is run again
    episode = tmp_path / "episodes" / f"{spec.key}.json"
    stamp = episode.stat().st_mtime_ns
    assert SS.run_capture_sweep([spec], Models(), tmp_path, progress=False) == rows
    assert episode.stat().st_mtime_ns != stamp and SS.states_path(tmp_path, spec.key).is_file()
    stamp = episode.stat().st_mtime_ns
    SS.run_capture_sweep([spec], Models(), tmp_path, progress=False)
    assert episode.stat().st_mtime_ns == stamp  # both on disk: nothing re-run


def test_restore_puts_back_the_exact_state(captured):
    _, _, states = captured
    env = SS.scoring_env()
    try:
        for st in states[::7]:
            obs = SS.restore(env, st)
            assert np.array_equal(SS.integration_state(env), st.state)
            assert obs["object_poses"].shape == (5, 7)
    finally:
        env.close()


def _fake(i, method, subtask, holding, source, into=5.0):
    return SS.StartState(
        f"k{i}",
        source,
        method,
        "u",
        100,
        1.0,
        into,
        subtask,
        "approach",
        holding,
        (),
        float(holding),
        np.zeros(3),
    )


def test_select_stratifies_by_method_sub_task_and_grasp():
    cands = [
        _fake(i, m, "grape_in_drawer", i % 3 == 0, f"ep{i % 5}")
        for i, m in enumerate(["direct", "assistron"] * 30)
    ]
    cands.append(_fake(999, "direct", "grape_in_drawer", False, "ep9", into=0.2))
    chosen = SS.select(cands, per_cell=6, seed=1)
    assert len(chosen) == 12 and "k999" not in {s.key for s in chosen}  # too early
    for m in ("direct", "assistron"):
        mine = [s for s in chosen if s.method == m]
        assert len(mine) == 6 and sum(s.holding for s in mine) == 3
        assert len({s.source for s in mine}) >= 3  # spread over episodes
    assert [s.key for s in chosen] == [s.key for s in SS.select(cands, per_cell=6, seed=1)]


def test_states_round_trip_and_bad_files_are_refused(tmp_path, captured):
    _, _, states = captured
    path = SS.write_states(tmp_path / "s.npz", states[:5])
    back = SS.read_states(path)
    assert [s.meta() for s in back] == [s.meta() for s in states[:5]]
    assert all(np.array_equal(a.state, b.state) for a, b in zip(back, states[:5], strict=True))
    np.savez(tmp_path / "bad.npz", format=np.array("something else"))
    with pytest.raises(DataError, match="not a start-state file"):
        SS.read_states(tmp_path / "bad.npz")


class _Still:
    """A policy that holds the arm still with the gripper open."""

    from assistron.core.interfaces import ActionLayout

    layout = ActionLayout()
    privileged = True

    def plan(self, request):
        return np.zeros((15, 8))


def test_score_prior_reports_reach_success_and_failures(captured):
    _, _, states = captured
    far = [s for s in states if not s.holding][:2]
    rep = SS.score_prior(_Still(), far, time_s=1.0, progress=False)
    assert rep["overall"]["n"] == 2 and rep["overall"]["success"] == 0.0
    assert all(o["failure"] in ("approach", "contact") for o in rep["outcomes"])
    assert set(rep["per_subtask"]) == {s.subtask for s in far}


def test_the_shipped_data_set_covers_every_sub_task_and_restores():
    assert SS.DATASET.is_file(), f"the frozen start states must ship at {SS.DATASET}"
    states = SS.load_dataset()
    assert {s.subtask for s in states} == {
        "open_drawer",
        "grape_in_drawer",
        "avocado_in_box",
        "marker_in_red_cup",
        "toothpaste_in_blue_cup",
    }
    assert any(s.holding for s in states) and {s.method for s in states} == {"direct", "assistron"}
    env = SS.scoring_env()
    try:
        st = dataclasses.replace(states[0])
        SS.restore(env, st)
        assert np.array_equal(SS.integration_state(env), st.state)
    finally:
        env.close()


def test_a_probe_episode_begins_in_its_frozen_state_with_its_person_and_sub_task():
    from assistron.errors import ConfigError

    st = next(s for s in SS.load_dataset() if s.holding and s.method == "direct")
    (spec,) = SS.user_probe_specs(["direct"], [st.key], 1.0)
    assert (spec.user.name, spec.seed, spec.subtasks) == (st.user, st.scene_seed, (st.subtask,))
    env = SS.scoring_env()
    try:
        SS.restore(env, st)
        tcp0 = env.data.site_xpos[env.model.site("tcp").id].copy()
    finally:
        env.close()
    seen = []

    def observe(env, user, loop, t):
        seen.append((env.data.site_xpos[env.model.site("tcp").id].copy(), user.subtask))

    result = run_episode(spec, Models(), observer=observe)
    assert np.linalg.norm(seen[0][0] - tcp0) < 0.01  # one tick from the frozen hand
    assert seen[0][1] == st.subtask and result.subtasks == [st.subtask]
    first = result.timeline
    assert first["subtask"][0] == st.subtask
    assert result.protocol["start_state"] == st.key and result.key.endswith(f"__from-{st.key}")
    with pytest.raises(ConfigError, match="is on scene"):
        run_episode(dataclasses.replace(spec, seed=st.scene_seed + 1), Models())
    with pytest.raises(ConfigError, match="no frozen start state"):
        SS.user_probe_specs(["direct"], ["nowhere"], 1.0)
