"""The anatomy of mode switches, rule by rule on hand-made traces."""

from __future__ import annotations

import pytest

from assistron.experiments.switches import (
    Stretch,
    anatomy,
    idle_ticks_before,
    stretches,
    summarize,
)


def test_stretches_are_the_runs_of_one_mode():
    assert stretches(["auto", "auto", "assist", "auto"]) == [
        Stretch("auto", 0, 2),
        Stretch("assist", 2, 1),
        Stretch("auto", 3, 1),
    ]
    assert stretches([]) == []


def test_idle_ticks_count_back_to_the_last_input():
    assert idle_ticks_before([True, False, False, False], 4) == 3
    assert idle_ticks_before([False, False], 2) == 2  # never active


def _trace(spec):
    """``spec``: (mode, i_user) per tick."""
    return {
        "mode": [m for m, _ in spec],
        "i_user": [u for _, u in spec],
        "p_it": [None] * len(spec),
    }


def test_a_flapping_cycle_is_a_takeover_an_exit_after_the_hold_and_a_quick_retake():
    # AUTO 30 ticks; takeover: the person drives 20 ticks, lets go, the hold keeps ASSIST 16
    # idle ticks; AUTO 15 ticks (1 s); the person takes over again
    spec = [("auto", False)] * 30 + [("assist", True)] * 20 + [("assist", False)] * 16
    spec += [("auto", False)] * 15 + [("assist", True)] * 10
    a = anatomy(_trace(spec))
    assert (a.takeovers, a.handovers, a.retakes, a.quick_retakes) == (2, 0, 1, 1)
    assert a.auto_s == pytest.approx([2.0, 1.0])
    assert a.assist_s == pytest.approx([36 / 15])
    assert a.idle_at_exit_s == pytest.approx([16 / 15])
    assert a.auto_before_retake_s == pytest.approx([1.0])  # the first AUTO was no give-back


def test_a_handover_is_an_assist_switch_without_the_persons_input():
    spec = [("auto", False)] * 5 + [("assist", False)] * 5 + [("auto", False)] * 5
    a = anatomy(_trace(spec))
    assert (a.takeovers, a.handovers, a.retakes, a.assist_exits) == (0, 1, 0, 1)


def test_the_summary_pools_episodes_per_method():
    spec = [("auto", False)] * 15 + [("assist", True)] * 15 + [("auto", False)] * 15
    spec += [("assist", True)] * 15
    results = [{"method": "assistron", "timeline": _trace(spec)}] * 2 + [{"method": "direct"}]
    out = summarize(results)
    assert set(out) == {"assistron"}
    assert out["assistron"]["switches_per_min"] == pytest.approx(45.0)  # 6 switches in 8 s
    assert out["assistron"]["retakes_per_min"] == pytest.approx(15.0)
    assert out["assistron"]["quick_retake_share"] == 1.0
