"""Differential IK on the gymnasium-robotics Panda: mink QP vs. damped least squares."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest

from assistron.teleop.ik import IKConfig, TwistIK, benchmark_ik
from assistron.teleop.panda import (
    PANDA_ARM_JOINTS,
    PANDA_HOME,
    PANDA_VELOCITY_LIMITS,
    load_panda,
    panda_qpos,
)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_panda()


def gamepad_twists(n: int, seed: int = 0) -> np.ndarray:
    """Random twists at gamepad scale: |v| <= 0.15 m/s, |w| <= 0.6 rad/s."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 6))
    d[:, :3] *= 0.15 * rng.uniform(0.1, 1, (n, 1)) / np.linalg.norm(d[:, :3], axis=1, keepdims=True)
    d[:, 3:] *= 0.6 * rng.uniform(0.1, 1, (n, 1)) / np.linalg.norm(d[:, 3:], axis=1, keepdims=True)
    return d


def poses(n: int, seed: int = 1) -> list[np.ndarray]:
    """Arm configurations around home, away from singularities and joint limits."""
    rng = np.random.default_rng(seed)
    return [PANDA_HOME + rng.uniform(-0.3, 0.3, 7) for _ in range(n)]


def test_panda_scene_has_tcp_between_fingers(model: mujoco.MjModel) -> None:
    d = mujoco.MjData(model)
    d.qpos[:] = panda_qpos(model)
    mujoco.mj_kinematics(model, d)
    tcp = d.site("tcp").xpos
    lf, rf = d.body("panda0_leftfinger").xpos, d.body("panda0_rightfinger").xpos
    mid = (lf + rf) / 2
    axis = d.body("panda0_link7").xmat.reshape(3, 3)[:, 2]  # flange axis
    off = tcp - mid
    assert np.linalg.norm(off - off @ axis * axis) < 1e-6  # on the fingers' centre line
    assert 0.03 < off @ axis < 0.06  # ~4.5 cm past the finger bases, between the pads
    np.testing.assert_allclose(d.site("tcp").xpos, d.site("end_effector").xpos, atol=1e-9)


@pytest.mark.parametrize("method", ["mink", "dls"])
def test_achieved_twist_matches_command(model: mujoco.MjModel, method: str) -> None:
    ik = TwistIK(model, PANDA_ARM_JOINTS, method=method)  # type: ignore[arg-type]
    errs = []
    for q in poses(5):
        for xi in gamepad_twists(20):
            qd = ik.solve(q, xi)
            errs.append(np.linalg.norm(ik.achieved_twist(q, qd) - xi) / np.linalg.norm(xi))
    errs_a = np.asarray(errs)
    # Measured (damping 1e-4): median 1.1e-3, max 3.8e-3 relative error, both methods; it is the
    # bias of the damping (damping=0 gives ~1e-15 here but is unstable near singularities).
    assert np.median(errs_a) < 3e-3, np.median(errs_a)
    assert errs_a.max() < 1e-2, errs_a.max()


def test_mink_and_dls_agree(model: mujoco.MjModel) -> None:
    a = TwistIK(model, PANDA_ARM_JOINTS, method="mink")
    b = TwistIK(model, PANDA_ARM_JOINTS, method="dls")
    rel = []
    for q in poses(4):
        for xi in gamepad_twists(15, seed=3):
            qa, qb = a.solve(q, xi), b.solve(q, xi)
            rel.append(np.linalg.norm(qa - qb) / np.linalg.norm(qb))
    # Same damped least-squares objective when no constraint is active (measured max 2.3e-5).
    assert np.max(rel) < 1e-4, np.max(rel)


@pytest.mark.parametrize("method", ["mink", "dls"])
def test_tcp_frame_twist(model: mujoco.MjModel, method: str) -> None:
    base = TwistIK(model, PANDA_ARM_JOINTS, method=method)  # type: ignore[arg-type]
    tool = TwistIK(model, PANDA_ARM_JOINTS, IKConfig(frame="tcp"), method=method)  # type: ignore[arg-type]
    q = panda_qpos(model)
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    r = d.site("tcp").xmat.reshape(3, 3)
    xi_tool = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.3])  # approach along the tool axis + spin
    xi_base = np.concatenate([r @ xi_tool[:3], r @ xi_tool[3:]])
    np.testing.assert_allclose(tool.solve(q, xi_tool), base.solve(q, xi_base), atol=1e-8)
    np.testing.assert_allclose(tool.achieved_twist(q, tool.solve(q, xi_tool)), xi_tool, atol=2e-3)


def test_integrating_a_straight_line(model: mujoco.MjModel) -> None:
    """1 s of +x at 0.1 m/s at 15 Hz moves the TCP 0.1 m along x, orientation kept."""
    ik = TwistIK(model, PANDA_ARM_JOINTS, method="mink")
    d = mujoco.MjData(model)
    q = panda_qpos(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    p0, r0 = d.site("tcp").xpos.copy(), d.site("tcp").xmat.reshape(3, 3).copy()
    for _ in range(15):
        qd = ik.solve(q, np.array([0.1, 0, 0, 0, 0, 0]))
        q = q.copy()
        q[ik.qpos_ids] += qd / 15
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    np.testing.assert_allclose(d.site("tcp").xpos - p0, [0.1, 0, 0], atol=2e-3)
    r1 = d.site("tcp").xmat.reshape(3, 3)
    angle = np.arccos(np.clip((np.trace(r0.T @ r1) - 1) / 2, -1, 1))
    assert angle < 1e-2


def test_zero_twist_is_exact_zero_and_inputs_checked(model: mujoco.MjModel) -> None:
    for method in ("mink", "dls"):
        ik = TwistIK(model, PANDA_ARM_JOINTS, method=method)  # type: ignore[arg-type]
        qd = ik.solve(PANDA_HOME, np.zeros(6))
        assert qd.shape == (7,) and not np.any(qd)
        with pytest.raises(ValueError, match="6 finite"):
            ik.solve(PANDA_HOME, np.array([np.nan, 0, 0, 0, 0, 0]))
        with pytest.raises(ValueError, match="qpos must have shape"):
            ik.solve(np.zeros(3), np.ones(6))
    with pytest.raises(KeyError, match="site 'nope'"):
        TwistIK(model, PANDA_ARM_JOINTS, IKConfig(site="nope"))
    with pytest.raises(KeyError, match="joint 'j1'"):
        TwistIK(model, ["j1"])


@pytest.mark.parametrize("method", ["mink", "dls"])
def test_velocity_limits_respected(model: mujoco.MjModel, method: str) -> None:
    ik = TwistIK(model, PANDA_ARM_JOINTS, IKConfig(velocity_limits=0.2), method=method)  # type: ignore[arg-type]
    xi = np.array([0.15, 0.0, -0.1, 0.0, 0.6, 0.0])
    qd = ik.solve(PANDA_HOME, xi)
    assert np.max(np.abs(qd)) <= 0.2 + 1e-6
    free = TwistIK(model, PANDA_ARM_JOINTS, IKConfig(velocity_limits=None), method=method)  # type: ignore[arg-type]
    assert np.max(np.abs(free.solve(PANDA_HOME, xi))) > 0.2  # the limit was active
    if method == "dls":  # uniform scaling keeps the direction of the motion
        achieved = ik.achieved_twist(PANDA_HOME, qd)
        cos = achieved @ xi / np.linalg.norm(achieved) / np.linalg.norm(xi)
        assert cos > 0.999


def test_mink_respects_joint_position_limits(model: mujoco.MjModel) -> None:
    """Joint 4 sits 1 mrad from its upper limit (-0.4): mink will not push it past."""
    q = PANDA_HOME.copy()
    q[3] = -0.401
    ik = TwistIK(model, PANDA_ARM_JOINTS, method="mink")
    dt = ik.config.dt
    for xi in gamepad_twists(30, seed=7):
        qd = ik.solve(q, xi)
        assert q[3] + qd[3] * dt <= -0.4 + 1e-6


def test_ik_works_with_extra_dofs_in_the_scene() -> None:
    """Any model with a `tcp` site: objects' free joints and fingers are frozen, arm-only qd."""
    base = load_panda()
    spec = mujoco.MjSpec.from_string(
        """<mujoco><worldbody>
        <body name="arm"><joint name="a1" type="hinge" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02"/>
          <body pos="0.5 0 0"><joint name="a2" type="hinge" axis="0 1 0"/>
            <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.02"/>
            <body pos="0.4 0 0"><joint name="a3" type="hinge" axis="0 0 1"/>
              <geom type="sphere" size="0.02"/><site name="tcp" pos="0.1 0 0"/></body></body></body>
        <body name="box" pos="1 1 0"><freejoint/><geom type="box" size="0.05 0.05 0.05"/></body>
        </worldbody></mujoco>"""
    )
    m = spec.compile()
    assert base.nv == 9 and m.nv == 9  # 3 arm hinges + a 6-dof free joint
    cfg = IKConfig(velocity_limits=2.0, orientation_cost=0.0)
    mk = TwistIK(m, ["a1", "a2", "a3"], cfg, method="mink")
    dl = TwistIK(m, ["a1", "a2", "a3"], cfg, method="dls")
    q = m.qpos0.copy()
    q[1], q[2] = 0.5, 0.4
    xi = np.array([0.0, 0.05, 0.02, 0.0, 0.0, 0.0])
    qa = mk.solve(q, xi)
    assert qa.shape == (3,)
    np.testing.assert_allclose(mk.achieved_twist(q, qa)[:3], xi[:3], atol=1e-3)
    assert dl.solve(q, xi).shape == (3,)


def test_benchmark_reports(model: mujoco.MjModel) -> None:
    res = benchmark_ik(model, PANDA_ARM_JOINTS, panda_qpos(model), n=20)
    assert set(res) == {"mink", "dls"}
    for r in res.values():
        assert r["median_ms"] > 0 and r["median_rel_err"] < 5e-3
    np.testing.assert_array_equal(PANDA_VELOCITY_LIMITS, IKConfig().velocity_limits)


def test_infeasible_qp_falls_back_to_dls(model: mujoco.MjModel, caplog) -> None:  # type: ignore[no-untyped-def]
    """Joint 4 0.2 rad past its limit: more than 1/15 s at 2.175 rad/s can undo -> no QP."""
    q = PANDA_HOME.copy()
    q[3] = -0.2
    xi = np.array([0.05, 0, 0, 0, 0, 0])
    strict = TwistIK(model, PANDA_ARM_JOINTS, IKConfig(fallback_to_dls=False), method="mink")
    with pytest.raises(mink.NoSolutionFound):
        strict.solve(q, xi)
    ik = TwistIK(model, PANDA_ARM_JOINTS, method="mink")
    with caplog.at_level("WARNING"):
        qd = ik.solve(q, xi)
    assert ik.fallbacks == 1 and "infeasible" in caplog.text
    dls = TwistIK(model, PANDA_ARM_JOINTS, method="dls")
    np.testing.assert_allclose(qd, dls.solve(q, xi))
