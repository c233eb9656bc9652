"""Tests for assistron.control.safety.rules: each rule on its own, and the filter as their chain."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.control.safety import (
    RULE_ORDER,
    AccelerationLimit,
    EStop,
    FilterInput,
    GripperRange,
    PositionLimit,
    RejectNonFinite,
    SafetyConfig,
    SafetyFilter,
    VelocityLimit,
    Watchdog,
    Workspace,
    rules_for,
)

CFG = SafetyConfig()
N = CFG.dof
Q_MID = (CFG.lower + CFG.upper) / 2
ZERO = np.zeros(N)


def state(**kw) -> FilterInput:
    base = dict(q=Q_MID.copy(), qd_prev=ZERO.copy(), now=1.0, last_fresh=1.0, held_gripper=0.3)
    return FilterInput(**{**base, **kw})


def cmd(qd, grip=0.5) -> np.ndarray:
    return np.concatenate([np.broadcast_to(np.asarray(qd, dtype=float), (N,)), [grip]])


def assert_stop(result, kind: str, held: float) -> None:
    assert result.stop
    assert [v.kind for v in result.violations] == [kind]
    np.testing.assert_array_equal(result.command, np.r_[ZERO, held])


def test_estop_passes_unlatched_and_stops_latched():
    c = cmd(0.1)
    free = EStop().apply(c, state())
    assert not free.stop and not free.violations
    np.testing.assert_array_equal(free.command, c)
    latched = EStop().apply(c, state(estop_reason="button"))
    assert_stop(latched, "estop", 0.3)
    assert "button" in latched.violations[0].message


@pytest.mark.parametrize("where", ["command", "q", "qd_prev", "tcp_next", "now"])
def test_reject_nonfinite_names_the_input(where):
    c = cmd(0.1)
    kw = {"tcp_next": np.array([0.4, 0.0, 0.3])}
    if where == "command":
        c[2] = np.nan
    elif where == "now":
        kw["now"] = float("inf")
    else:
        arr = kw.get(where, state().q.copy() if where == "q" else ZERO.copy()).copy()
        arr[0] = np.nan
        kw[where] = arr
    result = RejectNonFinite().apply(c, state(**kw))
    assert_stop(result, "nonfinite", 0.3)
    assert where in result.violations[0].message
    assert not RejectNonFinite().apply(cmd(0.1), state(tcp_next=np.array([0.4, 0.0, 0.3]))).stop


def test_watchdog_stops_without_heartbeat_late_and_future():
    rule = Watchdog(period=0.1)
    assert not rule.apply(cmd(0.1), state(now=1.1, last_fresh=1.0)).stop
    assert_stop(rule.apply(cmd(0.1), state(last_fresh=None)), "stale", 0.3)
    assert_stop(rule.apply(cmd(0.1), state(now=1.2, last_fresh=1.0)), "stale", 0.3)
    assert_stop(rule.apply(cmd(0.1), state(now=0.9, last_fresh=1.0)), "stale", 0.3)


def test_velocity_limit_scales_uniformly_and_keeps_gripper():
    vmax = np.full(N, 1.0)
    raw = np.zeros(N)
    raw[:2] = [2.0, 1.0]
    result = VelocityLimit(vmax).apply(cmd(raw, 0.7), state())
    np.testing.assert_allclose(result.command[:2], [1.0, 0.5])
    assert result.command[-1] == 0.7
    assert [(v.kind, v.joint) for v in result.violations] == [("velocity", 0)]
    inside = VelocityLimit(vmax).apply(cmd(0.5), state())
    assert not inside.violations
    np.testing.assert_array_equal(inside.command, cmd(0.5))


def test_acceleration_limit_scales_the_change_and_yields_to_velocity():
    amax, vmax, dt = np.full(N, 1.5), np.full(N, 1.0), 0.1
    rule = AccelerationLimit(amax, dt, vmax)
    result = rule.apply(cmd(0.5), state())
    np.testing.assert_allclose(result.command[:-1], np.full(N, 0.15))
    assert {v.kind for v in result.violations} == {"acceleration"}
    # previous command far above vmax: the velocity limit wins, reported per joint
    fast = rule.apply(cmd(2.0), state(qd_prev=np.full(N, 3.0)))
    np.testing.assert_allclose(fast.command[:-1], vmax)
    assert {v.kind for v in fast.violations} == {"acceleration", "velocity_over_acceleration"}


def test_position_limit_per_joint_with_braking_report():
    q = Q_MID.copy()
    q[3] = CFG.upper[3] - CFG.position_margin  # at the margin: may only move away
    rule = PositionLimit(CFG.lower, CFG.upper, CFG.position_margin, CFG.vmax, CFG.amax, CFG.dt)
    result = rule.apply(cmd(0.2), state(q=q, qd_prev=np.full(N, 0.2)))
    assert result.command[3] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(np.delete(result.command[:-1], 3), np.full(N - 1, 0.2))
    assert [(v.kind, v.joint) for v in result.violations] == [("position", 3)]
    away = rule.apply(cmd(-0.2), state(q=q))
    assert not away.violations
    # at full speed into the band, braking needs more than the acceleration limit
    fast = rule.apply(cmd(CFG.vmax), state(q=q, qd_prev=CFG.vmax.copy()))
    assert ("position_over_acceleration", 3) in [(v.kind, v.joint) for v in fast.violations]


def test_position_limit_brakes_a_servo_target_that_leads_the_joint():
    """The arm's position-servo target past the margin while the measured joint is not: the
    target is what the arm will reach, so motion toward that limit is refused; motion toward
    the other limit is bounded by the measured joint, the nearer one on that side."""
    q = Q_MID.copy()
    q[3] = CFG.upper[3] - 3 * CFG.position_margin
    target = q.copy()
    target[3] = CFG.upper[3] - CFG.position_margin / 2
    rule = PositionLimit(CFG.lower, CFG.upper, CFG.position_margin, CFG.vmax, CFG.amax, CFG.dt)
    free = rule.apply(cmd(0.2), state(q=q, qd_prev=np.full(N, 0.2)))
    assert free.command[3] == pytest.approx(0.2)  # on the measured joint alone: allowed
    led = rule.apply(cmd(0.2), state(q=q, qd_prev=np.full(N, 0.2), q_target=target))
    assert led.command[3] == pytest.approx(0.0, abs=1e-12)
    assert [(v.kind, v.joint) for v in led.violations] == [("position", 3)]
    back = rule.apply(cmd(-0.2), state(q=q, q_target=target))
    assert back.command[3] == pytest.approx(-0.2) and not back.violations


def test_workspace_with_tcp_next_and_with_fk_recovery():
    lo, hi = np.array([0.0, -0.5, 0.0]), np.array([1.0, 0.5, 1.0])
    rule = Workspace(lo, hi, dt=0.1)
    out = rule.apply(cmd(0.1), state(tcp_next=np.array([1.2, 0.0, 0.5])))
    np.testing.assert_array_equal(out.command, np.r_[ZERO, 0.5])
    assert [v.kind for v in out.violations] == ["workspace"] and not out.stop
    assert not rule.apply(cmd(0.1), state(tcp_next=np.array([0.5, 0.0, 0.5]))).violations

    def fk(q):  # TCP x = 1.1 + q0: outside the box; q0 < 0 moves back toward it
        return np.array([1.1 + q[0], 0.0, 0.5])

    with_fk = Workspace(lo, hi, dt=0.1, fk=fk)
    q = np.zeros(N)
    back = with_fk.apply(cmd(-0.1), state(q=q))
    np.testing.assert_array_equal(back.command, cmd(-0.1))
    assert "allowed" in back.violations[0].message
    further = with_fk.apply(cmd(0.1), state(q=q))
    np.testing.assert_array_equal(further.command[:-1], ZERO)


@pytest.mark.parametrize(
    ("grip", "safe", "flagged"), [(-0.2, 0.0, True), (0.4, 0.4, False), (1.5, 1.0, True)]
)
def test_gripper_range_clips(grip, safe, flagged):
    result = GripperRange().apply(cmd(0.1, grip), state())
    assert result.command[-1] == safe
    np.testing.assert_array_equal(result.command[:-1], np.full(N, 0.1))
    assert bool(result.violations) is flagged


def test_rules_for_follows_rule_order():
    assert tuple(type(r) for r in rules_for(CFG)) == RULE_ORDER


def test_filter_is_the_chain_of_its_rules():
    rng = np.random.default_rng(0)
    f = SafetyFilter(CFG)
    f.heartbeat(0.0)
    qd_prev = ZERO.copy()
    for _ in range(40):
        q = rng.uniform(CFG.lower, CFG.upper)
        c = np.r_[rng.normal(scale=1.5, size=N), rng.uniform(-0.5, 1.5)]
        s = FilterInput(q=q, qd_prev=qd_prev, now=0.0, last_fresh=0.0, held_gripper=0.0)
        chained, kinds = c, []
        for rule in rules_for(CFG):
            chained, found, _stop = rule.apply(chained, s)
            kinds += [v.kind for v in found]
        out = f.filter(c, q, qd_prev, 0.0)
        np.testing.assert_array_equal(out.command, chained)
        assert [v.kind for v in out.violations] == kinds
        qd_prev = out.velocity.copy()


def test_filter_rebuilds_rules_when_config_changes():
    f = SafetyFilter(CFG)
    f.heartbeat(0.0)
    before = f.rules
    assert f.rules is before
    f.config = SafetyConfig(velocity_scale=0.1)
    out = f.filter(cmd(0.0, 0.0) + np.r_[np.full(N, 0.05), 0.0], Q_MID, ZERO, 0.0)
    assert np.all(np.abs(out.velocity) <= f.config.vmax + 1e-12)
    assert f.rules is not before
