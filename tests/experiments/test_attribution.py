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
