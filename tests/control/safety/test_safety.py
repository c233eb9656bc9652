"""Tests for assistron.control.safety: limits, priorities, watchdog, e-stop, NaN/Inf rejection."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from assistron.control.safety import (
    SafetyConfig,
    SafetyFilter,
    braking_velocity,
    clip_acceleration,
    clip_velocity_uniform,
    position_velocity_bounds,
)

CFG = SafetyConfig()
DT = CFG.dt
LO, HI, VMAX, AMAX = CFG.lower, CFG.upper, CFG.vmax, CFG.amax
Q_MID = (LO + HI) / 2
ZERO = np.zeros(7)
TOL = 1e-9


def fresh(cfg=CFG, fk=None, t=0.0) -> SafetyFilter:
    f = SafetyFilter(cfg, fk=fk)
    f.heartbeat(t)
    return f


def cmd(qd, grip=0.0):
    return np.concatenate([np.asarray(qd, dtype=float), [grip]])


def kinds(out):
    return [v.kind for v in out.violations]


# ------------------------------------------------------------------ config


def test_panda_defaults():
    assert CFG.dof == 7 and DT == pytest.approx(1 / 15)
    np.testing.assert_allclose(VMAX, 0.5 * np.array([2.175] * 4 + [2.61] * 3))
    np.testing.assert_allclose(AMAX, [15, 7.5, 10, 12.5, 15, 20, 20])
    assert LO[3] == -3.0718 and HI[5] == 3.7525


def test_robot_agnostic_dof():
    cfg = SafetyConfig(
        velocity_limits=(1.0, 1.0),
        acceleration_limits=(100.0, 100.0),
        position_lower=(-1.0, -1.0),
        position_upper=(1.0, 1.0),
        velocity_scale=1.0,
    )
    f = fresh(cfg)
    out = f.filter(np.array([0.5, -3.0, 0.2]), np.zeros(2), np.array([0.5, -1.0]), 0.0)
    np.testing.assert_allclose(out.velocity, [0.5 / 3, -1.0])
    assert out.gripper == 0.2


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"acceleration_limits": (1.0,) * 6}, "acceleration_limits"),
        ({"velocity_scale": 0.0}, "velocity_scale"),
        ({"velocity_limits": (1.0,) * 6 + (-1.0,)}, "velocity_limits"),
        ({"position_margin": 2.0}, "position_margin"),
        ({"workspace_lower": (1.0, 0.0, 0.0)}, "workspace"),
        ({"dt": 0.0}, "dt"),
    ],
)
def test_config_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SafetyConfig(**kwargs)


# ------------------------------------------------------------------ pure pieces


def test_uniform_velocity_scaling_keeps_direction():
    vmax = np.array([1.0, 1.0, 2.0])
    qd, s = clip_velocity_uniform(np.array([4.0, -1.0, 2.0]), vmax)
    np.testing.assert_allclose(qd, [1.0, -0.25, 0.5])
    assert s == pytest.approx(0.25)
    qd, s = clip_velocity_uniform(np.array([0.5, 0.1, 0.0]), vmax)
    assert s == 1.0 and qd.tolist() == [0.5, 0.1, 0.0]


def test_acceleration_scaling_keeps_direction_of_change():
    qd, s = clip_acceleration(np.array([1.0, 0.5]), np.zeros(2), np.array([3.0, 30.0]), 0.1)
    np.testing.assert_allclose(qd, [0.3, 0.15])
    assert s == pytest.approx(0.3)


def test_braking_envelope_formula_and_bounds():
    a, dt = np.array([15.0]), 1 / 15
    for d in [0.0, 1e-4, 0.01, 0.1, 1.0]:
        v = braking_velocity(np.array([d]), a, dt)
        assert v[0] * dt + v[0] ** 2 / (2 * a[0]) == pytest.approx(d, abs=1e-12)
        assert v[0] * dt <= d + 1e-15
    assert braking_velocity(np.array([-0.3]), a, dt)[0] == 0.0
    lo, hi = position_velocity_bounds(Q_MID, LO, HI, 0.05, VMAX, AMAX, DT)
    np.testing.assert_allclose(hi, VMAX)  # far from the limits: only the velocity limit
    np.testing.assert_allclose(lo, -VMAX)


# ------------------------------------------------------------------ rules


def test_velocity_clipped_with_message():
    cfg = SafetyConfig(acceleration_limits=(1e6,) * 7)
    out = fresh(cfg).filter(cmd([0, 0, 4.1, 0, 0, 0, 0]), Q_MID, ZERO, 0.0)
    assert out.velocity[2] == pytest.approx(VMAX[2])
    assert "joint 3 velocity 4.1 rad/s exceeds limit 1.09" in out.reasons[0]
    assert kinds(out) == ["velocity"]


def test_in_limit_command_passes_unchanged():
    qd = np.array([0.05, -0.02, 0.03, 0.0, 0.01, 0.0, -0.04])
    out = fresh().filter(cmd(qd, 0.7), Q_MID, qd, 0.0)
    assert out.ok and not out.stopped
    np.testing.assert_array_equal(out.command, cmd(qd, 0.7))


def test_acceleration_limited_relative_to_previous():
    out = fresh().filter(cmd([1.0, 0, 0, 0, 0, 0, 0]), Q_MID, ZERO, 0.0)
    assert out.velocity[0] == pytest.approx(AMAX[0] * DT)  # 15 rad/s^2 * 1/15 s = 1.0 ...
    assert "acceleration" not in kinds(out)  # ... exactly the limit
    out = fresh().filter(cmd([0, 1.0, 0, 0, 0, 0, 0]), Q_MID, ZERO, 0.0)
    assert out.velocity[1] == pytest.approx(AMAX[1] * DT) and "acceleration" in kinds(out)


def test_nonfinite_anywhere_rejects_whole_command():
    f = fresh()
    f.filter(cmd(ZERO, 0.8), Q_MID, ZERO, 0.0)
    for bad in [
        dict(command=cmd([np.nan, 0, 0, 0, 0, 0, 0], 0.8)),
        dict(command=cmd(ZERO, np.inf)),
        dict(q=np.where(np.arange(7) == 3, np.nan, Q_MID)),
        dict(qd_prev=np.full(7, -np.inf)),
        dict(tcp_next=np.array([0.5, np.nan, 0.3])),
    ]:
        args = dict(command=cmd([0.1] * 7, 0.1), q=Q_MID, qd_prev=ZERO, now=0.0) | bad
        out = f.filter(**args)
        assert out.stopped and kinds(out) == ["nonfinite"]
        np.testing.assert_array_equal(out.velocity, ZERO)
        assert out.gripper == 0.8  # held, not the commanded 0.1
        assert next(iter(bad)) in out.reasons[0]


def test_first_command_holds_measured_gripper():
    out = SafetyFilter().filter(cmd(ZERO), Q_MID, ZERO, 0.0, q_grip=0.6)
    assert out.stopped and out.gripper == 0.6  # no heartbeat yet: stale, gripper held


def test_watchdog():
    f = fresh(t=10.0)
    assert not f.filter(cmd(ZERO), Q_MID, ZERO, 10.0 + 2 * DT).stopped  # exactly 2 periods
    out = f.filter(cmd([0.1] * 7, 1.0), Q_MID, ZERO, 10.2)
    assert out.stopped and out.velocity.tolist() == [0.0] * 7
    assert "stale command: last fresh command 0.200 s ago" in out.reasons[0]
    f.heartbeat(10.25)
    assert not f.filter(cmd(ZERO), Q_MID, ZERO, 10.25).stopped
    assert f.filter(cmd(ZERO), Q_MID, ZERO, 10.0).stopped  # clock went backwards
    assert "no fresh command" in SafetyFilter().filter(cmd(ZERO), Q_MID, ZERO, 0.0).reasons[0]


def test_estop_latched_until_reset():
    f = fresh()
    f.estop("operator button")
    for k in range(3):
        f.heartbeat(k * DT)
        out = f.filter(cmd([0.1] * 7, 0.5), Q_MID, ZERO, k * DT)
        assert out.stopped and kinds(out) == ["estop"] and "operator button" in out.reasons[0]
        np.testing.assert_array_equal(out.velocity, ZERO)
    f.reset()
    out = f.filter(cmd([0.1] * 7, 0.5), Q_MID, ZERO, 2 * DT)
    assert out.ok and out.velocity[0] == pytest.approx(0.1)


def test_gripper_clipped():
    out = fresh().filter(cmd(ZERO, 1.7), Q_MID, ZERO, 0.0)
    assert out.gripper == 1.0 and kinds(out) == ["gripper"]
    assert fresh().filter(cmd(ZERO, -3.0), Q_MID, ZERO, 0.0).gripper == 0.0


def test_position_margin_blocks_motion_toward_limit_only():
    q = Q_MID.copy()
    q[3] = HI[3] - 0.03  # inside the 0.05 margin band of joint 4's upper limit
    toward = fresh().filter(cmd([0, 0, 0, 0.5, 0, 0, 0]), q, np.r_[0, 0, 0, 0.5, 0, 0, 0], 0.0)
    assert toward.velocity[3] == 0.0 and "joint 4" in toward.reasons[0]
    away = fresh().filter(cmd([0, 0, 0, -0.5, 0, 0, 0]), q, np.r_[0, 0, 0, -0.5, 0, 0, 0], 0.0)
    assert away.ok and away.velocity[3] == -0.5


def test_position_has_priority_over_acceleration():
    """Full speed toward a limit 1 mm away: the brake needs more than the acceleration limit;
    position safety wins and the excess is reported."""
    q = Q_MID.copy()
    q[0] = HI[0] - 0.051
    qd_prev = np.zeros(7)
    qd_prev[0] = VMAX[0]
    out = fresh().filter(cmd(qd_prev), q, qd_prev, 0.0)
    assert q[0] + out.velocity[0] * DT <= HI[0] - 0.05 + 1e-12
    assert "position_over_acceleration" in kinds(out)
    assert abs(out.velocity[0] - qd_prev[0]) / DT > AMAX[0]


@pytest.mark.parametrize("joint", range(7))
def test_closed_loop_approach_brakes_within_acceleration_limits(joint):
    """Driving a joint at full speed into its limit from far away: the braking envelope stops it
    before the margin without ever exceeding the acceleration limit."""
    f = SafetyFilter()
    q, qd = Q_MID.copy(), ZERO.copy()
    want = np.zeros(7)
    want[joint] = VMAX[joint]
    for k in range(300):
        f.heartbeat(k * DT)
        out = f.filter(cmd(want), q, qd, k * DT)
        assert "position_over_acceleration" not in kinds(out), out.reasons
        assert np.all(np.abs(out.velocity - qd) <= AMAX * DT * (1 + TOL))
        qd = out.velocity
        q = q + qd * DT
        assert q[joint] <= HI[joint] - CFG.position_margin + 1e-9
    assert q[joint] > HI[joint] - CFG.position_margin - 0.01  # it did get close
    assert abs(qd[joint]) < 1e-3


def test_workspace_with_tcp_next():
    out = fresh().filter(cmd([0.1] * 7), Q_MID, np.full(7, 0.1), 0.0, tcp_next=np.r_[0.5, 0, -0.1])
    assert kinds(out) == ["workspace"] and out.velocity.tolist() == [0.0] * 7
    assert "outside workspace box" in out.reasons[0]
    ok = fresh().filter(cmd([0.1] * 7), Q_MID, np.full(7, 0.1), 0.0, tcp_next=np.r_[0.5, 0, 0.5])
    assert ok.ok


def test_workspace_with_fk_allows_recovery():
    def fk(q):
        return np.array([0.5, 0.0, 0.01 + q[0]])  # TCP height follows joint 1

    q = Q_MID.copy()
    q[0] = 0.0  # TCP z = 0.01 < 0.02: outside
    down = fresh(fk=fk).filter(cmd([-0.1, 0, 0, 0, 0, 0, 0]), q, np.r_[-0.1, 0, 0, 0, 0, 0, 0], 0)
    assert down.velocity.tolist() == [0.0] * 7 and "zero velocity" in down.reasons[-1]
    up = fresh(fk=fk).filter(cmd([0.1, 0, 0, 0, 0, 0, 0]), q, np.r_[0.1, 0, 0, 0, 0, 0, 0], 0)
    assert up.velocity[0] == pytest.approx(0.1) and "allowed" in up.reasons[0]
    q[0] = 0.5  # inside; a command that would leave the box
    leave = fresh(fk=fk).filter(cmd([0, 0, 0, 0, 0, 0, 0]), q, ZERO, 0)
    assert leave.ok


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (dict(command=np.zeros(7)), "command"),
        (dict(command=[0.0] * 8), "command"),
        (dict(command=np.zeros(8, dtype=complex)), "command"),
        (dict(command=np.zeros(8, dtype=bool)), "command"),
        (dict(command=np.array(["x"] * 8)), "command"),
        (dict(q=np.zeros((7, 1))), "q"),
        (dict(qd_prev=np.zeros(8)), "qd_prev"),
        (dict(now="0"), "now"),
        (dict(tcp_next=np.zeros(2)), "tcp_next"),
    ],
)
def test_malformed_inputs_raise_value_error_naming_argument(args, name):
    base = dict(command=np.zeros(8), q=Q_MID, qd_prev=ZERO, now=0.0)
    with pytest.raises(ValueError, match=rf"^{name} "):
        fresh().filter(**(base | args))


def test_heartbeat_rejects_nonfinite_time():
    with pytest.raises(ValueError, match="now"):
        SafetyFilter().heartbeat(float("nan"))


def test_safe_command_to_dict():
    out = fresh().filter(cmd(ZERO, 2.0), Q_MID, ZERO, 0.0)
    row = json.loads(json.dumps(out.to_dict()))
    assert row["command"][-1] == 1.0 and row["violations"][0]["kind"] == "gripper"


# ------------------------------------------------------------------ property

wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10, 10),
    st.sampled_from([0.0, 1e308, -1e308, 5e-324]),
)
unit = st.floats(0, 1)


@settings(max_examples=400, deadline=None)
@given(
    command=hnp.arrays(float, 8, elements=wild),
    u_q=hnp.arrays(float, 7, elements=unit),
    u_qd=hnp.arrays(float, 7, elements=st.floats(-1, 1)),
    gap=st.floats(0, 2 * DT),
)
def test_property_output_always_safe(command, u_q, u_qd, gap):
    q = LO + u_q * (HI - LO)
    qd_prev = u_qd * VMAX
    f = SafetyFilter()
    f.filter(cmd(ZERO, 0.3), q, ZERO, -1.0, q_grip=0.3)  # establishes a held gripper
    f.heartbeat(0.0)
    out = f.filter(command, q, qd_prev, gap)
    qd, grip = out.velocity, out.gripper
    assert np.all(np.isfinite(out.command))
    assert 0.0 <= grip <= 1.0
    assert np.all(np.abs(qd) <= VMAX * (1 + TOL))
    q_next = q + qd * DT
    assert np.all(q_next >= LO - TOL) and np.all(q_next <= HI + TOL)
    m = CFG.position_margin
    inside = (q >= LO + m) & (q <= HI - m)
    assert np.all((q_next >= LO + m - TOL)[inside]) and np.all((q_next <= HI - m + TOL)[inside])
    # in the margin band a joint never moves further toward the limit
    assert np.all(qd[q > HI - m] <= 0) and np.all(qd[q < LO + m] >= 0)
    if not np.all(np.isfinite(command)):
        assert out.stopped and np.all(qd == 0.0) and grip == 0.3
        return
    assert not out.stopped
    plo, phi = position_velocity_bounds(q, LO, HI, m, VMAX, AMAX, DT)
    feasible = np.maximum(plo, qd_prev - AMAX * DT) <= np.minimum(phi, qd_prev + AMAX * DT)
    acc_ok = np.abs(qd - qd_prev) <= AMAX * DT * (1 + TOL) + 1e-12
    # acceleration holds wherever position safety allows it; elsewhere it is reported
    assert np.all(acc_ok[feasible])
    flagged = {v.joint for v in out.violations if v.kind == "position_over_acceleration"}
    assert flagged == set(np.flatnonzero(~acc_ok).tolist())
    assert all(not feasible[j] for j in flagged)


@settings(max_examples=100, deadline=None)
@given(command=hnp.arrays(float, 8, elements=wild), late=st.floats(2 * DT * 1.01, 100))
def test_property_watchdog_and_estop_exactly_zero(command, late):
    f = fresh()
    out = f.filter(command, Q_MID, ZERO, late)
    assert out.stopped and np.all(out.velocity == 0.0)
    f.heartbeat(late)
    f.estop()
    out = f.filter(command, Q_MID, ZERO, late)
    assert out.stopped and np.all(out.velocity == 0.0) and 0.0 <= out.gripper <= 1.0


def test_a_hold_stops_one_call_at_once_without_latching():
    """A robot fault (a stale camera, a frozen arm clock): zero velocity now, braking not
    limited by the acceleration rule, the gripper held, and the next call unaffected."""
    f = SafetyFilter(SafetyConfig())
    f.heartbeat(0.0)
    cfg = SafetyConfig()
    q, moving = (cfg.lower + cfg.upper) / 2, np.full(7, 0.5)
    cmd = np.concatenate([moving, [1.0]])
    f.filter(cmd, q, moving, 0.0)  # the gripper last sent: closed
    held = f.filter(cmd, q, moving, 0.01, hold="camera wrist: no frames")
    assert held.stopped and np.all(held.command[:7] == 0) and held.command[7] == 1.0
    assert [v.kind for v in held.violations] == ["hold"] and not f.estopped
    f.heartbeat(0.02)
    after = f.filter(cmd, q, moving, 0.02)
    np.testing.assert_allclose(after.command[:7], moving)
