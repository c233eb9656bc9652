"""A minimal Franka Panda model for IK tests and benchmarks (the MJCF gymnasium-robotics ships).

The full scene lives in :mod:`assistron.sim`; this is only the arm + hand of
``gymnasium_robotics/envs/assets/kitchen_franka/franka_assets`` (``assets.xml`` + ``chain.xml``),
located through the installed package (no import of gymnasium), with a ``tcp`` site added to the
last link between the fingers: at the pose of the file's own ``end_effector`` site (0.21 m along
the flange axis, yawed -45 deg so that its axes line up with the hand).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np

from assistron.core.robot_specs import PANDA
from assistron.errors import MissingFileError

PANDA_ARM_JOINTS: tuple[str, ...] = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
"""Arm joint names in the gymnasium-robotics Panda MJCF."""

PANDA_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
"""A comfortable, non-singular arm configuration (rad), within the MJCF's joint ranges."""

PANDA_VELOCITY_LIMITS = np.array(PANDA.velocity_limits)
"""Franka joint velocity limits (rad/s): :data:`assistron.core.robot_specs.PANDA`'s."""


def franka_assets_dir() -> Path:
    """Directory of the Franka MJCF shipped by gymnasium-robotics."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise MissingFileError(
            "gymnasium-robotics is not installed (it ships the Panda MJCF): "
            "pip install gymnasium-robotics"
        )
    d = Path(next(iter(spec.submodule_search_locations)))
    d = d / "envs" / "assets" / "kitchen_franka" / "franka_assets"
    if not (d / "chain.xml").is_file():
        raise MissingFileError(f"no chain.xml under {d}: reinstall gymnasium-robotics")
    return d


def load_panda(tcp_site: str = "tcp", tcp_offset: float = 0.21) -> mujoco.MjModel:
    """Compile arm + hand with a ``tcp_site`` ``tcp_offset`` m along the flange (link7) axis."""
    d = franka_assets_dir()
    xml = f"""<mujoco model="assistron_teleop_panda">
  <include file="{d / "assets.xml"}"/>
  <compiler meshdir="{d / "meshes"}"/>
  <worldbody><include file="{d / "chain.xml"}"/></worldbody>
</mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    spec.body("panda0_link7").add_site(
        name=tcp_site, pos=[0.0, 0.0, tcp_offset], quat=[0.92388, 0.0, 0.0, -0.382683]
    )
    return spec.compile()


def panda_qpos(model: mujoco.MjModel, arm_q: np.ndarray = PANDA_HOME) -> np.ndarray:
    """Full ``qpos`` with the arm at ``arm_q`` and the fingers at ``qpos0``."""
    q = model.qpos0.copy()
    for name, v in zip(PANDA_ARM_JOINTS, arm_q, strict=True):
        q[model.jnt_qposadr[model.joint(name).id]] = v
    return q
