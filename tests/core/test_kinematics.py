"""assistron.core.kinematics: the one home of the site Jacobian, DLS and rotation helpers."""

import math

import mujoco
import numpy as np

from assistron.core import kinematics as K
from assistron.teleop.panda import PANDA_ARM_JOINTS, load_panda, panda_qpos


def test_site_jacobian_matches_finite_differences():
    model = load_panda()
    data = mujoco.MjData(model)
    data.qpos[:] = panda_qpos(model)
    mujoco.mj_forward(model, data)
    site = model.site("tcp").id
    dofs = K.joint_dofs(model, PANDA_ARM_JOINTS)
    jac = K.site_jacobian(model, data, site, dofs)
    assert jac.shape == (6, 7)
    p0 = data.site_xpos[site].copy()
    eps = 1e-6
    for j, dof in enumerate(dofs):
        d2 = mujoco.MjData(model)
        d2.qpos[:] = data.qpos
        d2.qpos[model.jnt_qposadr[model.joint(PANDA_ARM_JOINTS[j]).id]] += eps
        mujoco.mj_kinematics(model, d2)
        np.testing.assert_allclose((d2.site_xpos[site] - p0) / eps, jac[:3, j], atol=1e-4)
        assert dof == model.jnt_dofadr[model.joint(PANDA_ARM_JOINTS[j]).id]


def test_dls_is_the_damped_least_squares_minimiser():
    rng = np.random.default_rng(0)
    jac, twist, damping = rng.normal(size=(6, 7)), rng.normal(size=6), 1e-3
    qd = K.dls(jac, twist, damping)
    # normal equations of |J qd - xi|^2 + damping |qd|^2
    np.testing.assert_allclose((jac.T @ jac + damping * np.eye(7)) @ qd, jac.T @ twist, atol=1e-9)
    np.testing.assert_allclose(jac @ K.dls(jac, twist, 0.0), twist, atol=1e-9)  # exact at 0


def test_rotation_helpers_round_trip():
    r = K.top_down(0.3)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(K.rotation_error(r, r), 0.0, atol=1e-9)
    rz = K.axis_angle(np.array([0, 0, 2.0]), 0.5)  # the axis need not be unit length
    np.testing.assert_allclose(K.rotation_error(rz @ r, r), [0, 0, 0.5], atol=1e-9)
    np.testing.assert_allclose(rz, K.rot_z(0.5), atol=1e-12)
    q = np.array([math.cos(0.35), 0.0, 0.0, math.sin(0.35)])
    assert math.isclose(K.yaw_of_quat(q), 0.7, abs_tol=1e-12)
    assert math.isclose(K.wrap_half_turn(math.pi + 0.2), 0.2, abs_tol=1e-12)
    np.testing.assert_array_equal(K.up_by(0.1), [0.0, 0.0, 0.1])
