"""Observation features of the privileged-state prior: proprioception, TCP pose, object poses.

PRIVILEGED: the object poses come from the simulator (the env's ``object_poses``), which a
real VLA never sees. Layout of the raw vector (:data:`FEATURE_NAMES`): proprio (7 joints +
gripper), TCP position (3) and rotation columns (6), then per object ``present``, ``pos`` (3,
base frame), ``rel`` (3, relative to the TCP), ``rot`` (6: the first two columns of its rotation
matrix). The TCP pose is forward kinematics of the joints on the scene's own MuJoCo model, so only
the env observation is needed at inference. An object the scene does not hold has
``present = 0`` and its other features zeroed after normalization. Why these features:
``docs/decisions.md``.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from assistron.policies.state.config import NUM_OBJECTS, OBJECT_FEATURE_DIM, PROPRIO_DIM
from assistron.sim.objects import state_row_names

ABSENT_Z = -0.3
"""An object whose centre is this far below the table top (m) is not in the scene."""

OBJECT_ROWS: tuple[str, ...] = state_row_names()
"""Rows of ``object_poses`` (:func:`assistron.sim.objects.state_row_names`)."""


def _feature_names() -> tuple[str, ...]:
    names = [f"q{i}" for i in range(1, 8)] + ["gripper"]
    names += [f"tcp_{a}" for a in "xyz"] + [f"tcp_r{r}{c}" for c in (0, 1) for r in range(3)]
    for obj in OBJECT_ROWS:
        names += [f"{obj}_present"] + [f"{obj}_{a}" for a in "xyz"]
        names += [f"{obj}_rel_{a}" for a in "xyz"]
        names += [f"{obj}_r{r}{c}" for c in (0, 1) for r in range(3)]
    return tuple(names)


FEATURE_NAMES: tuple[str, ...] = _feature_names()
TCP_SLICE = slice(PROPRIO_DIM, PROPRIO_DIM + 9)
OBJECT_START = PROPRIO_DIM + 9


def object_slice(k: int) -> slice:
    """Columns of object ``k`` (present flag first) in the feature vector."""
    start = OBJECT_START + k * OBJECT_FEATURE_DIM
    return slice(start, start + OBJECT_FEATURE_DIM)


def present_columns() -> list[int]:
    """Columns of the present flags."""
    return [object_slice(k).start for k in range(NUM_OBJECTS)]


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions ``w x y z`` -> (..., 3, 3) rotation matrices."""
    q = np.asarray(quat, np.float64)
    q = q / np.clip(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12, None)
    w, x, y, z = (q[..., i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


class ForwardKinematics:
    """TCP pose from the 7 arm joint angles, on the scene's MuJoCo model (built once)."""

    def __init__(self) -> None:
        import mujoco

        from assistron.sim import scene

        self._mujoco = mujoco
        self.model = scene.build_model(scene.SceneConfig())
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in scene.ARM_JOINTS])
        self._site = m.site(scene.TCP_SITE).id
        self._lock = threading.Lock()

    def tcp(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 7) joint angles -> TCP positions (N, 3) and rotation matrices (N, 3, 3)."""
        q = np.asarray(joints, np.float64).reshape(-1, 7)
        pos = np.empty((len(q), 3))
        rot = np.empty((len(q), 3, 3))
        with self._lock:  # one MjData, shared
            for i, qi in enumerate(q):
                self.data.qpos[self._qadr] = qi
                self._mujoco.mj_kinematics(self.model, self.data)
                pos[i] = self.data.site_xpos[self._site]
                rot[i] = self.data.site_xmat[self._site].reshape(3, 3)
        return pos, rot


_FK: list[ForwardKinematics] = []


def forward_kinematics() -> ForwardKinematics:
    """A process-wide :class:`ForwardKinematics` (the scene model is built once)."""
    if not _FK:
        _FK.append(ForwardKinematics())
    return _FK[0]


def raw_features(
    joint_position: Any, gripper_position: Any, object_poses: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Raw feature vectors (N, F) float32 and the present mask (N, 5) of N observations.

    ``joint_position`` (N, 7) or (7,), ``gripper_position`` (N, 1), (N,) or (1,),
    ``object_poses`` (N, 5, 7) or (5, 7). Raises ValueError on wrong shapes or NaN.
    """
    q = np.asarray(joint_position, np.float64)
    q = q.reshape(1, -1) if q.ndim == 1 else q
    g = np.asarray(gripper_position, np.float64).reshape(len(q), -1)
    p = np.asarray(object_poses, np.float64)
    p = p[None] if p.ndim == 2 else p
    if q.shape[1:] != (7,) or g.shape[1:] != (1,) or p.shape != (len(q), NUM_OBJECTS, 7):
        raise ValueError(
            "the state prior needs joint_position (7,), gripper_position (1,) and the "
            f"privileged object_poses ({NUM_OBJECTS}, 7) per observation; got "
            f"{q.shape}, {g.shape}, {p.shape}"
        )
    if not (np.isfinite(q).all() and np.isfinite(g).all() and np.isfinite(p).all()):
        raise ValueError("observation contains NaN or Inf (joints, gripper or object poses)")
    tcp_pos, tcp_rot = forward_kinematics().tcp(q)
    n = len(q)
    present = p[:, :, 2] > ABSENT_Z
    obj_rot = quat_to_matrix(p[:, :, 3:])[..., :, :2]  # (N, 5, 3, 2): first two columns
    blocks = [
        q,
        g,
        tcp_pos,
        tcp_rot[:, :, :2].transpose(0, 2, 1).reshape(n, 6),
    ]
    per_obj = np.concatenate(
        [
            present[..., None].astype(np.float64),
            p[:, :, :3],
            p[:, :, :3] - tcp_pos[:, None],
            obj_rot.transpose(0, 1, 3, 2).reshape(n, NUM_OBJECTS, 6),
        ],
        axis=-1,
    )
    per_obj[~present] = 0.0
    per_obj[..., 0] = present
    feats = np.concatenate([*blocks, per_obj.reshape(n, -1)], axis=1).astype(np.float32)
    return feats, present
