"""A model's action space: how its actions become the robot's joint velocities, and back.

Assistron executes robot units: 7 joint velocities in rad/s and a gripper position 0 (open) ..
1 (closed), one action per control step. A policy's *model* may speak another unit; its
:class:`~assistron.core.interfaces.ActionLayout` names the space (``action_space``) and a speed
factor (``speed``), and one rule converts both ways:

* ``joint_velocity`` -- the model's actions are robot units (the embedded stand-in, the state
  prior, LeRobot checkpoints trained on rad/s). Identity: a chunk leaves exactly as it came.
* ``droid`` -- DROID's joint-velocity action (openpi's ``pi05_droid``): a unitless velocity
  in [-1, 1] per joint. DROID's ``RobotIKSolver.joint_velocity_to_delta`` scales the 7-vector
  by ``1 / max|v|`` when ``max|v| > 1`` (its direction kept), then moves each joint
  ``0.2 rad * v`` per 15 Hz step: **1.0 = 3 rad/s**. openpi's DROID client
  (``examples/droid/main.py``) binarizes the gripper at 0.5 and clips every dim to [-1, 1]
  before stepping the robot. Here the 7 joints are max-norm scaled first (DROID's robot-side
  rule: the direction of motion is kept, so the clip that follows cannot change a joint), the
  gripper is binarized (> 0.5 -> 1.0 closed, else 0.0 open) and clipped. openpi's client clips
  *per joint* before DROID's rule, which only differs from this when some ``|v| > 1`` (beyond
  DROID's data range): ``[2, 0.5]`` is ``[3, 1.5]`` rad/s there and ``[3, 0.75]`` here, the
  same direction as the model asked for.

The speed factor multiplies the executed joint velocities (and divides the user's command on
the way in): 1.0 (the default) is the scale the checkpoint was trained at. The paper authors'
own deployment integrates ``v / 15`` per 15 Hz step, i.e. ``v`` rad/s: a third of DROID's
scale, ``speed = 1/3``. It never changes the control rate or the gripper.

The user's measurement goes the other way with the same linear gain ``g`` per dim
(``3 * speed`` for DROID's joints, ``speed`` for ``joint_velocity``, 1 for the gripper):
``u_model = u / g`` and ``Sigma_model = Sigma_u / g^2`` (the gain convention of
:mod:`assistron.core.measurement`), so a command converted to model units and executed again is
the command (below the max-norm saturation, which only ever slows the arm).

Pure numpy and :mod:`assistron.errors`; below :mod:`assistron.core.interfaces` in the import graph.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from assistron.errors import ConfigError
from assistron.util.registry import Registry

__all__ = [
    "AUTHORS_SPEED",
    "DEFAULT_ACTION_SPACE",
    "DROID_CONTROL_HZ",
    "DROID_MAX_JOINT_DELTA",
    "DROID_RAD_PER_S",
    "DROID_REPLAN_STEPS",
    "DROID_START_POSE",
    "GRIPPER_THRESHOLD",
    "ActionSpace",
    "action_space_names",
    "check_speed",
    "get_action_space",
    "measurement_gain",
    "model_unit_caps",
    "register_action_space",
    "to_model_units",
    "to_robot_units",
]

ARM_DOF = 7
"""Joint velocities at the front of every executed action; the gripper follows at dim 7."""

DROID_MAX_JOINT_DELTA = 0.2
"""rad per step at |v| = 1 (DROID ``RobotIKSolver.relative_max_joint_delta``, every joint)."""
DROID_CONTROL_HZ = 15.0
"""DROID's control rate (``DROID_CONTROL_FREQUENCY`` of openpi's DROID client)."""
DROID_RAD_PER_S = DROID_MAX_JOINT_DELTA * DROID_CONTROL_HZ
"""A DROID joint-velocity action of 1.0 in rad/s: 0.2 rad per 1/15 s = 3 rad/s."""
GRIPPER_THRESHOLD = 0.5
"""openpi's DROID client closes the gripper (1.0) above this, else opens it (0.0)."""

DROID_REPLAN_STEPS = 8
"""openpi's DROID client (``examples/droid/main.py``) executes 8 steps of each chunk open loop."""
DROID_START_POSE = (0.0, -math.pi / 5, 0.0, -4 * math.pi / 5, 0.0, 3 * math.pi / 5, 0.0)
"""DROID's ``RobotEnv.reset_joints``: every DROID episode starts here (``droid/robot_env.py``)."""

AUTHORS_SPEED = 1 / 3
"""The paper authors' deployment integrates a DROID action ``v`` as ``v`` rad/s: a third of
DROID's scale. ``assistron policy import-openpi`` stores it as the checkpoint's default speed."""

DEFAULT_ACTION_SPACE = "joint_velocity"
MAX_SPEED = 1.0
"""The speed factor is a fraction of the trained scale: never faster than the data."""

Converter = Callable[[np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class ActionSpace:
    """A registered action space (see the module docstring).

    ``joint_gain``: rad/s per model unit of a joint at speed 1 (the linear part of the rule,
    used for the user's measurement). ``execute(actions, speed)``: ``(H, D >= 8)`` model
    actions -> robot units, dims past the gripper untouched. ``identity``: the rule is the
    identity at speed 1 (the chunk is returned as it came, bit for bit).

    How a real arm executes these actions, as the data's robot did: ``execution`` is
    ``velocity`` (a joint velocity per step) or ``position`` (DROID's: a joint position target,
    the measured joints plus one step of the velocity; ``assistron.robots.franka_motion``).
    ``replan_steps``: the steps of a chunk executed before the next is asked for, as the
    model's own client does (None: the loop's default). ``start_pose``: the joints every
    episode of the data started from (None: the arm's own home).
    """

    name: str
    summary: str
    joint_gain: float
    execute: Converter
    identity: bool = False
    execution: str = "velocity"
    replan_steps: int | None = None
    start_pose: tuple[float, ...] | None = None


ACTION_SPACES: Registry[ActionSpace] = Registry("action space")
"""Every action space a policy may declare, by name."""


def register_action_space(space: ActionSpace) -> ActionSpace:
    """Add ``space`` to the registry (a second space of the same name is refused)."""
    if not (math.isfinite(space.joint_gain) and space.joint_gain > 0):
        raise ValueError(f"action space {space.name!r}: joint_gain must be positive")
    return ACTION_SPACES.add(space.name, space, space.summary)


def action_space_names() -> tuple[str, ...]:
    """Every registered action space."""
    return ACTION_SPACES.names()


def get_action_space(name: str) -> ActionSpace:
    """The registered space ``name``, else a :class:`ConfigError` naming the choices."""
    if not isinstance(name, str) or name not in ACTION_SPACES:
        raise ACTION_SPACES.unknown(name, f" ({ACTION_SPACES.help_text()})")
    return ACTION_SPACES.get(name)


def check_unit(action_space: str | None, speed: float | None) -> float | None:
    """A spec's unit options (``?action_space=NAME&speed=F``, either may be absent) checked:
    a known action space, a speed in (0, 1]; returns the speed as a float (None if absent)."""
    if action_space is not None:
        get_action_space(action_space)
    return None if speed is None else check_speed(speed)


def check_speed(speed: float) -> float:
    """``speed`` as a float if it lies in (0, 1], else a :class:`ConfigError`."""
    try:
        value = float(speed)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"the speed factor must be a number in (0, 1]; got {speed!r}") from exc
    if not (math.isfinite(value) and 0.0 < value <= MAX_SPEED):
        raise ConfigError(
            f"the speed factor must lie in (0, {MAX_SPEED:g}]; got {speed!r} (1 = the speed the "
            "checkpoint was trained at; the paper authors' deployment ran 1/3 of DROID's scale)"
        )
    return value


def _actions(actions: np.ndarray) -> np.ndarray:
    arr = np.asarray(actions, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] < ARM_DOF + 1:
        raise ValueError(
            f"actions must be (D,) or (H, D) with D >= {ARM_DOF + 1} (7 joints + gripper); "
            f"got shape {arr.shape}"
        )
    return arr


def _joint_velocity(actions: np.ndarray, speed: float) -> np.ndarray:
    """rad/s already: scaled by ``speed`` (1 = returned unchanged)."""
    arr = _actions(actions)
    if speed == 1.0:
        return arr
    out = arr.copy()
    out[..., :ARM_DOF] *= speed
    return out


def droid_max_norm(velocity: np.ndarray) -> np.ndarray:
    """DROID's ``joint_velocity_to_delta`` limit: each step's 7-vector divided by ``max|v|``
    where that exceeds 1 (direction kept); ``(..., 7)`` -> the same shape."""
    v = np.asarray(velocity, dtype=np.float64)
    peak = np.max(np.abs(v), axis=-1, keepdims=True)
    return np.where(peak > 1.0, v / np.maximum(peak, 1.0), v)


def _droid(actions: np.ndarray, speed: float) -> np.ndarray:
    """DROID joint velocity (unitless, 1.0 = 3 rad/s) + gripper position -> robot units."""
    out = _actions(actions).copy()
    joints = np.clip(droid_max_norm(out[..., :ARM_DOF]), -1.0, 1.0)
    out[..., :ARM_DOF] = joints * (DROID_RAD_PER_S * speed)
    out[..., ARM_DOF] = np.where(out[..., ARM_DOF] > GRIPPER_THRESHOLD, 1.0, 0.0)
    return out


JOINT_VELOCITY = register_action_space(
    ActionSpace(
        "joint_velocity",
        "joint velocities in rad/s and a gripper position 0 open .. 1 closed (robot units)",
        joint_gain=1.0,
        execute=_joint_velocity,
        identity=True,
    )
)
DROID = register_action_space(
    ActionSpace(
        "droid",
        "DROID joint velocity (max|v| <= 1, 1.0 = 0.2 rad per 15 Hz step = 3 rad/s) and a "
        "gripper position binarized at 0.5 (openpi's pi05_droid)",
        joint_gain=DROID_RAD_PER_S,
        execute=_droid,
        execution="position",
        replan_steps=DROID_REPLAN_STEPS,
        start_pose=DROID_START_POSE,
    )
)


def to_robot_units(actions: np.ndarray, action_space: str, speed: float = 1.0) -> np.ndarray:
    """``(H, D)`` (or ``(D,)``) model actions -> robot units, per step (float64).

    ``joint_velocity`` at speed 1 returns ``actions`` as float64 unchanged (bit-identical).
    """
    space = get_action_space(action_space)
    return space.execute(actions, check_speed(speed))


def measurement_gain(action_space: str, speed: float = 1.0, dims: int = ARM_DOF + 1) -> np.ndarray:
    """The linear gain ``g`` (robot units per model unit) of the first ``dims`` executed dims:
    the joints' ``joint_gain * speed``, 1 for the gripper and any dim past it."""
    space = get_action_space(action_space)
    gain = np.ones(dims)
    gain[: min(dims, ARM_DOF)] = space.joint_gain * check_speed(speed)
    return gain


def to_model_units(
    measurement: np.ndarray,
    variance: np.ndarray | float,
    action_space: str,
    speed: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The user's measurement (robot units, ``(..., k)``) and its variance -> model units:
    ``u / g`` and ``Sigma / g^2`` (``inf`` stays ``inf``: unmeasured)."""
    u = np.asarray(measurement, dtype=np.float64)
    var = np.broadcast_to(np.asarray(variance, dtype=np.float64), u.shape)
    gain = measurement_gain(action_space, speed, u.shape[-1])
    return u / gain, var / gain**2


def model_unit_caps(action_space: str, speed: float, vmax: np.ndarray) -> np.ndarray:
    """The largest |model action| per joint that executes unscaled under joint velocity caps
    ``vmax`` (rad/s, the safety filter's): ``vmax / (joint_gain * speed)``. A chunk beyond
    them is slowed (the safety filter scales every joint of a step by one factor)."""
    space = get_action_space(action_space)
    return np.asarray(vmax, dtype=np.float64) / (space.joint_gain * check_speed(speed))
