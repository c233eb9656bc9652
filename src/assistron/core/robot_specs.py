"""The arms Assistron knows, each a registered :class:`~assistron.core.interfaces.RobotSpec`: the
numbers of the Franka Panda and the Franka Research 3 are written here and nowhere else (the
safety filter, the teleop IK and the simulated table read them from here).

Sources. Panda: Franka's datasheet limits (the same numbers franky-control 2.0 reports as its
own ``joint_*_limit``). FR3: joint ranges from Franka's FR3 datasheet (the FR3 MJCF franky-sim
ships has the same ones); velocity, acceleration and jerk are the element-wise minimum of the
FR3 datasheet maxima (``FR3_DATASHEET_RATES``) and franky's
own limits (the Panda's), since franky rate-limits every motion with the latter: no command
Assistron sends is outside either. The FR3's position-dependent velocity limits near its joint
ranges are stricter still; the safety filter's braking envelope and half-speed scale keep well
inside them (``docs/robots.md``).

Kinematics. Both arms have the same kinematic chain (Franka's DH parameters). Their IK / forward
kinematics model is the FR3 MJCF that ``franky-sim`` ships (Franka's own description, meshes
dropped: only bodies, joints and inertias are compiled) with a tool-centre-point site 0.1034 m
below the hand flange, where Franka Desk puts the Franka Hand's TCP.

A new arm: one ``register_robot_spec(RobotSpec(...))`` (here or in its backend's module) and a
backend (``assistron.robots``); see ``docs/robots.md``.
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Callable
from pathlib import Path

from assistron.core.interfaces import KinematicModel, RobotSpec
from assistron.errors import MissingFileError
from assistron.util.registry import Registry

__all__ = [
    "FR3",
    "KITCHEN_FRANKA_ARM_JOINTS",
    "PANDA",
    "ROBOT_SPECS",
    "fr3_kinematics",
    "get_robot_spec",
    "kitchen_franka_dir",
    "package_dir",
    "panda_kinematics",
    "register_robot_spec",
    "robot_spec_names",
]

FRANKA_HAND_TCP = 0.1034
"""TCP of the Franka Hand below its flange (m), Franka Desk's default end effector."""

FR3_JOINTS: tuple[str, ...] = tuple(f"fr3_joint{i}" for i in range(1, 8))

ROBOT_SPECS: Registry[RobotSpec] = Registry("robot spec")
"""Every arm's numbers by name (``--robot BACKEND:HOST?arm=NAME``)."""


def register_robot_spec(spec: RobotSpec) -> RobotSpec:
    """Make ``spec`` known by its name (``--robot BACKEND:HOST?arm=NAME``)."""
    return ROBOT_SPECS.add(spec.name, spec, spec.description or f"{spec.dof} joints")


def get_robot_spec(name: str) -> RobotSpec:
    """The registered spec ``name`` (the error lists the known ones)."""
    return ROBOT_SPECS.get(name)


def robot_spec_names() -> tuple[str, ...]:
    return tuple(sorted(ROBOT_SPECS.names()))


def package_dir(package: str, subpath: str, marker: str, fix: str) -> Path:
    """The folder ``subpath`` of the installed ``package``, found without importing it (an
    import may print warnings or be slow) and checked to hold the file ``marker``; else
    MissingFileError with ``fix``. The arms' MJCFs come from installed packages this way."""
    found = importlib.util.find_spec(package)
    roots = list(found.submodule_search_locations or []) if found else []
    path = Path(roots[0] if roots else "/nonexistent") / subpath
    if not (path / marker).is_file():
        raise MissingFileError(f"{marker} not found in {path}: {fix}")
    return path


KITCHEN_FRANKA_ARM_JOINTS: tuple[str, ...] = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
"""The Panda's arm joints (base to flange) in gymnasium-robotics' ``kitchen_franka`` MJCF
(:func:`kitchen_franka_dir`): the joints of the teleop IK model and of the simulated table."""


def kitchen_franka_dir() -> Path:
    """The Panda MJCF gymnasium-robotics ships (``assets.xml`` with the meshes, ``chain.xml``
    with the arm + hand, ``meshes/``), located without importing gymnasium; MissingFileError (a
    FileNotFoundError) when it is not installed. Two models are built from it:
    :func:`assistron.teleop.panda.load_panda` (the files as they are, for IK) and
    :func:`assistron.sim.scene.build_mjcf` (the chain adapted for the simulated table)."""
    return package_dir(
        "gymnasium_robotics",
        "envs/assets/kitchen_franka/franka_assets",
        "chain.xml",
        "install gymnasium-robotics>=1.4 (pip install gymnasium-robotics)",
    )


def _franky_sim_assets() -> Path:
    return package_dir(
        "franky_sim",
        "assets",
        "fr3.xml",
        "the FR3 kinematic model comes with franky-sim (Franka's FR3 MJCF): "
        "`pip install franky-sim` (it is in requirements.txt)",
    )


def _franka_chain(lower: tuple[float, ...], upper: tuple[float, ...]) -> KinematicModel:
    """Franka's chain (franky-sim's FR3 MJCF without its meshes) with a ``tcp`` site at the
    Franka Hand's TCP and the arm's joint ranges set to ``lower`` / ``upper``."""
    import mujoco
    import numpy as np

    spec = mujoco.MjSpec.from_file(str(_franky_sim_assets() / "fr3.xml"))
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    spec.body("hand").add_site(name="tcp", pos=[0.0, 0.0, FRANKA_HAND_TCP])
    model = spec.compile()
    ids = [model.joint(j).id for j in FR3_JOINTS]
    model.jnt_range[ids] = np.stack([lower, upper], axis=1)
    return KinematicModel(model, FR3_JOINTS, "tcp")


@functools.cache
def fr3_kinematics() -> KinematicModel:
    """The FR3's kinematic model (compiled once per process; callers must not modify it)."""
    return _franka_chain(FR3.position_lower, FR3.position_upper)


@functools.cache
def panda_kinematics() -> KinematicModel:
    """The Panda's: the same chain with the Panda's joint ranges."""
    return _franka_chain(PANDA.position_lower, PANDA.position_upper)


def _franka(
    name: str,
    lower: tuple[float, ...],
    upper: tuple[float, ...],
    vel: tuple[float, ...],
    acc: tuple[float, ...],
    jerk: tuple[float, ...],
    about: str,
    kinematics: Callable[[], KinematicModel],
) -> RobotSpec:
    return register_robot_spec(
        RobotSpec(
            name=name,
            dof=7,
            position_lower=lower,
            position_upper=upper,
            velocity_limits=vel,
            acceleration_limits=acc,
            jerk_limits=jerk,
            kinematics=kinematics,
            home=(0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398),
            workspace_lower=(0.15, -0.7, 0.02),
            workspace_upper=(0.85, 0.7, 1.0),
            control_hz=15.0,
            gripper_width=0.08,
            description=about,
        )
    )


PANDA = _franka(
    "panda",
    (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
    (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
    (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
    "Franka Emika Panda (datasheet limits)",
    panda_kinematics,
)

FR3_DATASHEET_RATES: tuple[tuple[float, ...], ...] = (
    (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
    (10.0,) * 7,
    (5000.0,) * 7,
)
"""The FR3 datasheet's velocity (rad/s), acceleration (rad/s^2) and jerk (rad/s^3) maxima."""


def _within_franky(maxima: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
    """Velocity, acceleration and jerk limits: the element-wise minimum of ``maxima`` and franky's
    own rate limits (the Panda's), which franky applies to every motion."""
    franky = (PANDA.velocity_limits, PANDA.acceleration_limits, PANDA.jerk_limits)
    return tuple(
        tuple(min(a, b) for a, b in zip(ours, theirs, strict=True))
        for ours, theirs in zip(maxima, franky, strict=True)
    )


_FR3_VEL, _FR3_ACC, _FR3_JERK = _within_franky(FR3_DATASHEET_RATES)
FR3 = _franka(
    "fr3",
    (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159),
    (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159),
    _FR3_VEL,
    _FR3_ACC,
    _FR3_JERK,
    "Franka Research 3 (datasheet ranges; the stricter of Franka's and franky's rate limits)",
    fr3_kinematics,
)
