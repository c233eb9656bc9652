"""Kinematics shared by the scripted expert, teleoperation and the simulated users.

Small pure functions on MuJoCo models and numpy arrays: the world-aligned site Jacobian, damped
least squares, and rotation helpers. The QP alternative (mink, with hard joint limits) sits
behind the same ``TwistIK`` interface in :mod:`assistron.teleop.ik`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

__all__ = [
    "axis_angle",
    "dls",
    "joint_dofs",
    "nullspace",
    "rot_z",
    "rotation_error",
    "site_jacobian",
    "top_down",
    "up_by",
    "wrap_half_turn",
    "yaw_of_quat",
]


def joint_dofs(model: mujoco.MjModel, joint_names: Sequence[str]) -> np.ndarray:
    """DoF addresses of the named joints (for slicing Jacobian columns and ``qvel``)."""
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in joint_names])


def site_jacobian(
    model: mujoco.MjModel, data: mujoco.MjData, site_id: int, dof_ids: np.ndarray
) -> np.ndarray:
    """World-aligned (6, n) site Jacobian ``[jacp; jacr]`` restricted to ``dof_ids``.

    Uses ``data`` as it is: its kinematics (``mj_kinematics`` + ``mj_comPos``, or a step)
    must be current.
    """
    jac = np.zeros((6, model.nv))
    mujoco.mj_jacSite(model, data, jac[:3], jac[3:], site_id)
    return jac[:, dof_ids]


def dls(jac: np.ndarray, twist: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares ``J^T (J J^T + damping I)^-1 twist``.

    ``damping`` is ``lambda^2`` (units of ``J J^T``); it minimises
    ``|J qd - twist|^2 + damping |qd|^2``.
    """
    jjt = jac @ jac.T
    jjt.flat[:: jjt.shape[0] + 1] += damping
    return jac.T @ np.linalg.solve(jjt, twist)


def nullspace(jac: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``(I - J^+ J) qd``: the part of joint velocity ``qd`` that does not move the site."""
    n = jac.shape[1]
    return (np.eye(n) - np.linalg.pinv(jac) @ jac) @ qd


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about ``axis`` (Rodrigues' formula); ``axis`` need
    not be unit length (it is normalized, with a 1e-12 guard against a zero axis)."""
    a = np.asarray(axis, float)
    a = a / (np.linalg.norm(a) + 1e-12)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame) taking orientation ``current`` to ``target``."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (target @ current.T).ravel())
    if q[0] < 0:
        q = -q
    angle = 2 * math.atan2(np.linalg.norm(q[1:]), q[0])
    n = np.linalg.norm(q[1:])
    return np.zeros(3) if n < 1e-9 else q[1:] / n * angle


def rot_z(yaw: float) -> np.ndarray:
    """Rotation by ``yaw`` about world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of_quat(quat: np.ndarray) -> float:
    """Yaw (rad) of a MuJoCo ``(w, x, y, z)`` quaternion."""
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


#: Top-down TCP orientation: tcp x = world x, tcp y (finger travel) = -world y, approach = -z.
R_DOWN = np.diag([1.0, -1.0, -1.0])


def top_down(yaw: float) -> np.ndarray:
    """Top-down grasp orientation with the finger-travel axis rotated by ``yaw``."""
    return rot_z(yaw) @ R_DOWN


def wrap_half_turn(yaw: float) -> float:
    """Equivalent grasp yaw (mod pi) closest to 0: parallel-jaw grasps are symmetric."""
    return (yaw + math.pi / 2) % math.pi - math.pi / 2


def up_by(dz: float) -> np.ndarray:
    """World offset of ``dz`` metres upward."""
    return np.array([0.0, 0.0, dz])
