"""experiments.attribution: each rule as a pure function, and a whole episode's trace."""

import pytest

from assistron.experiments import attribution as A


def stats(**kw):
    base = dict(subtask="grape_in_drawer", success=False, seconds=60.0, min_goal_dist=0.01)
    return A.SubtaskStats(**(base | kw))


def test_failure_causes_follow_the_documented_order():
    assert A.failure_cause(stats(success=True), True) is None
    assert A.failure_cause(stats(min_goal_dist=0.2), True) == "never reached"
    assert A.failure_cause(stats(), True) == "no handover"
    assert A.failure_cause(stats(), False) == "contact"  # Direct / VLA: nobody hands over
    flap = stats(handovers=3, switches=7)  # 7 switches in a minute
    assert A.failure_cause(flap, True) == "flapping"
    fight = stats(
        takeovers=1, switches=2, mode_s={"assist": 30.0}, assist_cmd_ticks=100, disagree_ticks=40
    )
    assert A.failure_cause(fight, True) == "fighting the prior"
    calm = stats(
        takeovers=1, switches=2, mode_s={"assist": 30.0}, assist_cmd_ticks=100, disagree_ticks=10
    )
    assert A.failure_cause(calm, True) == "contact"


def test_undo_stretches_count_auto_moving_away_from_the_goal():
    modes = ["auto"] * 4 + ["assist"] * 2 + ["auto"] * 3
    dist = [0.10, 0.12, 0.15, 0.20, 0.2, 0.1, 0.10, 0.11, 0.115]
    sec, m = A.undo_stretches(modes, dist, dt=0.5)
    assert sec == pytest.approx(2.0) and m == pytest.approx(0.10)  # only the first stretch


def test_an_undo_stretch_ends_where_the_goal_changes():
    modes = ["auto"] * 6
    dist = [0.02, 0.03, 0.04, 0.30, 0.29, 0.28]  # the drawer done, on to the grape (farther)
    aims = ["drawer"] * 3 + ["grape"] * 3
    assert A.undo_stretches(modes, dist, 0.5) == pytest.approx((3.0, 0.26))  # one goal: undo
    assert A.undo_stretches(modes, dist, 0.5, aims) == pytest.approx((0.0, 0.0))


def test_tiny_commands_are_not_judged_for_disagreement():
    import numpy as np

    assert A.command_cosine(np.array([0.004, 0.0, 0.0]), np.array([-0.1, 0, 0])) is None
    assert A.command_cosine(np.array([0.006, 0.0, 0.0]), np.array([-0.1, 0, 0])) == -1.0
    assert A.command_cosine(np.array([0.0, 0.05, 0.0]), np.array([0.0, 0.1, 0.1])) == 0.707
    assert A.command_cosine(np.array([0.0, 0.05, 0.0]), np.zeros(3)) == 0.0  # nothing moved


def test_a_redone_subtask_counts_once():
    first = stats(subtask="open_drawer", seconds=30.0, switches=2, min_goal_dist=0.01)
    redo = stats(subtask="open_drawer", seconds=30.0, switches=1, min_goal_dist=0.2, success=True)
    both = A.merged(first, redo)
    assert both.seconds == 60.0 and both.switches == 3 and both.min_goal_dist == 0.01
    assert both.success  # the sub-task's final outcome
    n = 30
    tl = {
        "t": [i / 15 for i in range(n)],
        "mode": ["assist"] * n,
        "subtask": ["open_drawer"] * 10 + ["avocado_in_box"] * 10 + ["open_drawer"] * 10,
        "goal_dist": [0.01] * n,
        "i_user": [True] * n,
        "cos_user": [None] * n,
        "touch": [False] * n,
    }
    result = {"key": "k", "method": "direct", "timeline": tl, "success": {"open_drawer": True}}
    drawer, avocado = A.episode_stats(result)
    assert drawer.subtask == "open_drawer" and drawer.seconds == pytest.approx(20 / 15)
    assert avocado.cause == "contact"


def test_the_goal_is_what_the_person_works_toward(blind_env_attr):
    import numpy as np

    from assistron.sim.subtasks import aim_point, get_subtask

    env = blind_env_attr
    env.reset(seed=0)
    m, d = env.model, env.data
    handle = d.site_xpos[m.site("handle").id]
    grape = get_subtask("grape_in_drawer").reach_point(m, d)
    assert np.array_equal(aim_point("grape_in_drawer", "drawer", m, d), handle)
    assert np.array_equal(aim_point("grape_in_drawer", "grape", m, d), grape)
    assert np.array_equal(aim_point("grape_in_drawer", None, m, d), grape)


@pytest.fixture(scope="module")
def blind_env_attr():
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield env
    env.close()


def test_episode_trace_becomes_per_subtask_stats():
    n = 30
    tl = {
        "t": [i / 15 for i in range(n)],
        "mode": ["auto"] * 10 + ["assist"] * 10 + ["auto"] * 10,
        "prompt": [""] * n,
        "p_it": [None] * n,
        "subtask": ["open_drawer"] * 20 + ["grape_in_drawer"] * 10,
        "goal_dist": [0.3 - 0.01 * i for i in range(20)] + [0.3] * 10,
        "i_user": [False] * 10 + [False] + [True] * 9 + [False] * 10,
        "i_ia": [False] * n,
        "cos_user": [None] * 11 + [0.9] * 4 + [0.0] * 5 + [None] * 10,
        "touch": [False] * 15 + [True] * 5 + [False] * 10,
    }
    result = {
        "key": "k",
        "method": "assistron",
        "timeline": tl,
        "success": {"open_drawer": True, "grape_in_drawer": False},
    }
    drawer, grape = A.episode_stats(result)
    assert drawer.success and drawer.cause is None and drawer.handovers == 1
    assert drawer.takeovers == 0 and drawer.switches == 1 and drawer.touched
    assert drawer.assist_cmd_ticks == 9 and drawer.disagree_ticks == 5
    assert grape.cause == "never reached" and grape.seconds == pytest.approx(10 / 15)
    summary = A.summarize([result])["assistron"]
    assert summary["causes_total"]["never reached"] == 1 and summary["subtasks"] == 2
    assert "| assistron | 2 |" in A.markdown({"assistron": summary})
    with pytest.raises(ValueError, match="re-run it"):
        A.episode_stats({"key": "old", "method": "direct", "timeline": {"t": []}, "success": {}})
