"""The seams of Assistron: small protocols and value types at the bottom of the import graph.

Everything above talks through these (``docs/architecture.md``):

* :class:`ChunkPolicy` -- a VLA that plans an action chunk, optionally fused with the user's
  command (:class:`Guidance`); it owns its :class:`ActionLayout` and its normalization. The
  embedded stand-in, LeRobot flow-matching policies and a remote policy server implement it.
* :class:`Detector` -- ``p_it`` from the wrist image.
* :class:`UserInterface` -> :class:`UserInput` -- a person at a device, or a simulated user.
* :class:`Mode` -- the control mode of Algorithm 1, logged every tick.
* :class:`Robot` -> :class:`RobotStep` -- the arm (the simulated table, a Franka through
  franky, ...) with its :class:`RobotSpec`: DOF, limits, kinematic model, workspace box.

This module imports only :mod:`assistron.errors`, :mod:`assistron.core.action_space` and numpy
(torch for type hints), so any layer may depend on it.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from assistron.core.action_space import ARM_DOF, DEFAULT_ACTION_SPACE, check_speed, get_action_space
from assistron.errors import ConfigError, PolicyOutputError

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = [
    "ARM_DOF",
    "ActionLayout",
    "ChunkPolicy",
    "ChunkRequest",
    "Detector",
    "Guidance",
    "KinematicModel",
    "Mode",
    "Robot",
    "RobotSpec",
    "RobotStep",
    "UserInput",
    "UserInterface",
    "check_chunk",
]

SIGMA_U_VAR = 5e-5
"""The default Sigma_u, (rad/s)^2 per joint in physical units (std 0.007 rad/s): near the
authors' full trust in u, chosen on the calibration population by the criterion in
docs/calibration.md (5e-3 and 5e-4 left the person 60% of sub-tasks, 5e-5 72.5%)."""


class Mode(enum.StrEnum):
    """Control mode of Algorithm 1 (a ``str``: ``Mode.ASSIST == "assist"``, JSON-friendly)."""

    AUTO = "auto"
    ASSIST = "assist"
    VOICE = "voice"
    STOP = "stop"


@dataclass(frozen=True)
class ActionLayout:
    """A policy's action chunk: ``horizon`` steps at ``fps`` Hz of ``action_dim`` model dims, the
    first ``executed_dims`` sent to the robot (7 joint velocities rad/s + gripper 0 open..1
    closed). DROID / the embedded policy: 15 x 32, 8 executed; LeRobot pi0.5: 50 x 32.

    ``action_space``: the unit of the *model's* actions (:mod:`assistron.core.action_space`:
    ``joint_velocity`` = rad/s, ``droid`` = openpi's pi05_droid, 1.0 = 3 rad/s), at ``speed``
    times the trained scale. :meth:`ChunkPolicy.plan` always returns robot units; the policy
    converts its chunk and the user's command with this rule.
    """

    horizon: int = 15
    action_dim: int = 32
    executed_dims: int = 8
    fps: float = 15.0
    action_space: str = DEFAULT_ACTION_SPACE
    speed: float = 1.0

    def __post_init__(self) -> None:
        for name in ("horizon", "action_dim", "executed_dims"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise ConfigError(f"invalid action layout: {name} must be an integer, got {v!r}")
        for name in ("fps", "speed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise ConfigError(f"invalid action layout: {name} must be a number, got {v!r}")
        if self.horizon < 1 or self.executed_dims < 1 or self.action_dim < self.executed_dims:
            raise ConfigError(
                f"invalid action layout {self}: need horizon >= 1 and "
                "1 <= executed_dims <= action_dim"
            )
        if self.executed_dims < ARM_DOF + 1:
            raise ConfigError(
                f"invalid action layout {self}: Assistron executes {ARM_DOF} joint velocities "
                "and a gripper, so executed_dims must be >= 8"
            )
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"invalid action layout {self}: fps must be positive")
        get_action_space(self.action_space)  # a ConfigError naming the choices
        object.__setattr__(self, "speed", check_speed(self.speed))
        if self.action_space == "droid" and self.executed_dims != ARM_DOF + 1:
            raise ConfigError(
                f"invalid action layout {self}: DROID's actions are {ARM_DOF} joint velocities "
                f"and a gripper, so executed_dims must be {ARM_DOF + 1}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain-python form (checkpoints, server metadata); ``action_space`` and ``speed``
        only where they are not the default (rad/s at the trained scale)."""
        d: dict[str, Any] = {
            "horizon": self.horizon,
            "action_dim": self.action_dim,
            "executed_dims": self.executed_dims,
            "fps": self.fps,
        }
        if self.action_space != DEFAULT_ACTION_SPACE or self.speed != 1.0:
            d["action_space"] = self.action_space
            d["speed"] = self.speed
        return d


@dataclass(frozen=True)
class Guidance:
    """The user's measurement and how to fuse it into the chunk (paper Sec. 4), in robot units.

    ``qd``: joint velocity from IK of the user's twist, (7,) rad/s (repeated over the horizon) or
    (H, 7). ``variance``: ``Sigma_u`` in (rad/s)^2, a scalar or one value per joint. ``gripper``:
    an optional gripper measurement (0 open .. 1 closed) with ``gripper_variance``. The policy
    normalizes both with its own statistics; its padded dims are never guided.
    ``blender``: the registered fusion (:mod:`assistron.control.blenders`: posterior, linear,
    diffusion, direct) with its ``params`` (posterior: ``jacobian`` "identity" | "vjp",
    ``max_weight``; linear: ``alpha``; diffusion: ``gamma``). ``start``: the first chunk step
    the command measures (asynchronous execution: the steps before it execute while the chunk
    is computed, so they belong to the frozen prefix, not to the person).
    """

    qd: np.ndarray
    variance: float | np.ndarray = SIGMA_U_VAR
    gripper: float | None = None
    gripper_variance: float = 0.01
    blender: str = "posterior"
    params: Mapping[str, Any] = field(default_factory=dict)
    start: int = 0

    def __post_init__(self) -> None:
        if int(self.start) != self.start or self.start < 0:
            raise ValueError(f"Guidance.start must be a step index >= 0; got {self.start}")
        qd = np.asarray(self.qd, dtype=np.float64)
        if qd.ndim not in (1, 2) or qd.shape[-1] != ARM_DOF:
            raise ValueError(
                f"Guidance.qd must be ({ARM_DOF},) or (H, {ARM_DOF}) joint velocities in rad/s; "
                f"got shape {qd.shape}"
            )
        if not np.all(np.isfinite(qd)):
            raise ValueError("Guidance.qd must be finite (rad/s)")
        var = np.asarray(self.variance, dtype=np.float64)
        if var.size not in (1, ARM_DOF) or not np.all(np.isfinite(var) & (var > 0)):
            raise ValueError(
                f"Guidance.variance must be positive and finite, a scalar or {ARM_DOF} values "
                f"in (rad/s)^2; got {self.variance!r}"
            )
        if self.gripper is not None and not (
            math.isfinite(self.gripper) and 0.0 <= self.gripper <= 1.0
        ):
            raise ValueError(f"Guidance.gripper must lie in [0, 1]; got {self.gripper}")
        if not (math.isfinite(self.gripper_variance) and self.gripper_variance > 0):
            raise ValueError("Guidance.gripper_variance must be positive and finite")
        object.__setattr__(self, "qd", qd)


@dataclass(frozen=True)
class ChunkRequest:
    """One call to a :class:`ChunkPolicy`.

    ``observation``: DROID keys (``exterior_image``, ``wrist_image`` (H, W, 3) uint8,
    ``joint_position`` (7,), ``gripper_position`` (1,)). ``guidance``: None = plain unguided
    inference (AUTO). ``noise``: the initial chunk (paper time t = 0) in the policy's
    normalized space, else drawn from ``generator``. ``num_steps``: Euler steps.

    Real-time chunking (asynchronous execution): ``prefix`` is the not-yet-executed rest of the
    chunk the robot is executing, ``(k, executed_dims)`` in robot units, aligned with the new
    chunk's first steps; its first ``inference_delay`` steps will execute while this chunk is
    computed and are inpainted (soft weights ramp to 0 at ``execution_horizon``, default
    ``min(k, horizon)``). None: a fresh chunk.
    """

    observation: Mapping[str, Any]
    prompt: str
    guidance: Guidance | None = None
    num_steps: int = 10
    noise: torch.Tensor | None = None
    generator: torch.Generator | None = None
    prefix: np.ndarray | None = None
    inference_delay: int = 0
    execution_horizon: int | None = None

    def __post_init__(self) -> None:
        if int(self.num_steps) != self.num_steps or self.num_steps < 1:
            raise ValueError(f"num_steps must be a positive integer; got {self.num_steps}")
        if int(self.inference_delay) != self.inference_delay or self.inference_delay < 0:
            raise ValueError(f"inference_delay must be >= 0 steps; got {self.inference_delay}")
        if self.prefix is not None:
            prefix = np.asarray(self.prefix, dtype=np.float64)
            if prefix.ndim != 2 or len(prefix) == 0 or not np.all(np.isfinite(prefix)):
                raise ValueError(
                    f"prefix must be a finite (k >= 1, executed_dims) chunk; got {prefix.shape}"
                )
            object.__setattr__(self, "prefix", prefix)
        if self.execution_horizon is not None and self.execution_horizon < 0:
            raise ValueError("execution_horizon must be >= 0 steps")


@runtime_checkable
class ChunkPolicy(Protocol):
    """A VLA as the loop sees it: a layout and one call that returns executed actions.

    ``plan`` returns ``(layout.horizon, layout.executed_dims)`` float64 actions in robot units
    (rad/s, gripper 0..1). It may raise :class:`assistron.errors.PolicyOutputError` (NaN, wrong
    shape) or :class:`assistron.errors.PolicyUnavailableError` (a remote server is down).
    """

    layout: ActionLayout

    def plan(self, request: ChunkRequest) -> np.ndarray: ...


def check_chunk(actions: Any, layout: ActionLayout) -> np.ndarray:
    """``actions`` as float64 if it is a finite ``(horizon, executed_dims)`` chunk, else
    :class:`~assistron.errors.PolicyOutputError` (the loop then holds the arm still)."""
    try:
        arr = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PolicyOutputError(
            f"policy chunk is not numeric ({exc}); holding the arm still"
        ) from exc
    want = (layout.horizon, layout.executed_dims)
    if arr.shape != want:
        raise PolicyOutputError(
            f"policy chunk has shape {arr.shape}; expected {want} executed actions "
            "(horizon x [7 joint velocities + gripper]); holding the arm still"
        )
    if not np.all(np.isfinite(arr)):
        raise PolicyOutputError("policy returned NaN/Inf actions; holding the arm still")
    return arr


@runtime_checkable
class Detector(Protocol):
    """``p_it`` in [0, 1] from the wrist image, routed by gripper state (paper Sec. 3)."""

    def predict(self, wrist_image: np.ndarray, gripper_open: bool) -> float: ...


@dataclass(frozen=True)
class UserInput:
    """One reading of the user. ``twist``: base-frame (6,) m/s, rad/s (zeros = idle).
    ``gripper``: A -> 1.0 / B -> 0.0 this tick, else None. ``talk``: push-to-talk held.
    ``transcript``: the prompt heard from the last utterance, once available. ``estop``: the
    e-stop button (latches). ``reset``: the person asks to clear a latched e-stop.
    ``message``: something to show and log (e.g. "gamepad disconnected")."""

    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    gripper: float | None = None
    talk: bool = False
    transcript: str | None = None
    estop: bool = False
    message: str | None = None
    reset: bool = False


class UserInterface(Protocol):
    """A person or a simulated user: a twist, gripper buttons, push-to-talk, and speech."""

    def read(
        self, observation: Mapping[str, Any], now: float, mode: Mode | None = None
    ) -> UserInput:
        """This tick's input; ``mode`` is what the screen shows (last tick's mode)."""
        ...


# --------------------------------------------------------------------------- robots


@dataclass(frozen=True)
class KinematicModel:
    """What IK and forward kinematics need of an arm: a MuJoCo model (``mujoco.MjModel``), the
    arm's joint names in it (command order) and the site at the tool centre point."""

    model: Any
    joints: tuple[str, ...]
    tcp_site: str


def _floats(name: str, values: Any, n: int | None = None) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if n is not None and len(out) != n:
        raise ConfigError(f"RobotSpec.{name} must have {n} entries (dof), got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(f"RobotSpec.{name} must be finite; got {out}")
    return out


@dataclass(frozen=True)
class RobotSpec:
    """One arm's numbers, written once (``assistron.core.robot_specs``: the Panda and the FR3; the
    simulated table's in ``assistron.sim.robot``). Vectors have ``dof`` entries, joints in
    command order; the command is ``dof`` joint velocities (rad/s) and one gripper value (0
    open .. 1 closed). ``kinematics()`` builds the arm's :class:`KinematicModel` (IK, forward
    kinematics for the workspace box); ``home`` is the posture the teleop IK pulls its
    redundant motion toward. The workspace box bounds the TCP in the base frame (metres): the
    cell's, set per cell. ``gripper_width``: fully open, metres."""

    name: str
    dof: int
    position_lower: tuple[float, ...]
    position_upper: tuple[float, ...]
    velocity_limits: tuple[float, ...]
    acceleration_limits: tuple[float, ...]
    jerk_limits: tuple[float, ...]
    kinematics: Any = field(compare=False, repr=False)
    home: tuple[float, ...]
    workspace_lower: tuple[float, float, float]
    workspace_upper: tuple[float, float, float]
    control_hz: float = 15.0
    gripper_width: float = 0.08
    description: str = ""

    def __post_init__(self) -> None:
        if int(self.dof) != self.dof or self.dof < 1:
            raise ConfigError(f"RobotSpec.dof must be a positive integer; got {self.dof}")
        for name in (
            "position_lower",
            "position_upper",
            "velocity_limits",
            "acceleration_limits",
            "jerk_limits",
            "home",
        ):
            object.__setattr__(self, name, _floats(name, getattr(self, name), self.dof))
        for name in ("workspace_lower", "workspace_upper"):
            object.__setattr__(self, name, _floats(name, getattr(self, name), 3))
        lo, hi = np.asarray(self.position_lower), np.asarray(self.position_upper)
        if not np.all(hi > lo):
            raise ConfigError(f"RobotSpec {self.name}: position_upper must exceed position_lower")
        for name in ("velocity_limits", "acceleration_limits", "jerk_limits"):
            if min(getattr(self, name)) <= 0:
                raise ConfigError(f"RobotSpec {self.name}: {name} must be > 0")
        if not np.all(np.asarray(self.workspace_upper) > np.asarray(self.workspace_lower)):
            raise ConfigError(f"RobotSpec {self.name}: the workspace box is empty (upper <= lower)")
        if not (math.isfinite(self.control_hz) and self.control_hz > 0):
            raise ConfigError(f"RobotSpec {self.name}: control_hz must be positive")
        if not (math.isfinite(self.gripper_width) and self.gripper_width > 0):
            raise ConfigError(f"RobotSpec {self.name}: gripper_width must be positive (m)")
        if not callable(self.kinematics):
            raise ConfigError(
                f"RobotSpec {self.name}: kinematics must build a KinematicModel (pass a "
                "callable that returns one)"
            )

    @property
    def dt(self) -> float:
        """One control period (s)."""
        return 1.0 / self.control_hz


@dataclass(frozen=True)
class RobotStep:
    """What a robot returns after a command (or a reset): the observation (DROID keys:
    ``joint_position`` (dof,), ``gripper_position`` (1,), ``exterior_image`` / ``wrist_image``
    (H, W, 3) uint8 RGB; ``joint_velocity`` (dof,) where measured; the simulated table adds
    privileged ``object_poses``), whether the episode ended, ``info`` (the simulation's task
    success, the end reason; empty on a real arm), ``faults``: problems that must hold the
    arm this tick without latching (a stale camera), each a sentence for the person, and
    ``position_target`` (dof,): where the arm's own position servo is driving the joints, when
    it leads the measured position (the simulated table's integrated velocity target; None for
    an arm that tracks the velocity command tightly): the safety filter's position limit
    brakes the farther of the two."""

    observation: Mapping[str, Any]
    terminated: bool = False
    truncated: bool = False
    info: Mapping[str, Any] = field(default_factory=dict)
    faults: tuple[str, ...] = ()
    position_target: np.ndarray | None = None


@runtime_checkable
class Robot(Protocol):
    """An arm the loop drives (``--robot SPEC``; :mod:`assistron.robots`).

    ``act`` sends one command -- ``spec.dof`` joint velocities (rad/s, already through the
    safety filter) and a gripper target (0 open .. 1 closed) -- valid for ``hold_s`` seconds:
    a real arm's motion ends if no new command follows in time while the client process lives
    (a stalled loop; a frozen or killed process is the arm controller's to stop: docs/robots.md).
    It returns the next observation (the simulation steps one control period; a real arm
    returns its latest state). ``hold`` stops the arm now (zero velocity); ``recover`` clears
    a latched robot error (only on the person's reset); ``kinematic_state`` gives the
    coordinates of ``spec.kinematics()``'s model (IK and forward kinematics use it).
    ``realtime``: the arm moves on its own clock (a real arm, franky-sim), so a late tick must
    not be made up by extra commands. ``act`` and ``reset`` raise
    :class:`assistron.errors.RobotError` for a reflex or control error (the loop latches its
    e-stop) and :class:`assistron.errors.RobotConnectionError` when the arm is gone.
    """

    spec: RobotSpec
    realtime: bool

    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> RobotStep: ...

    def act(self, command: np.ndarray, hold_s: float) -> RobotStep: ...

    def hold(self) -> None: ...

    def recover(self) -> None: ...

    def kinematic_state(self) -> np.ndarray: ...

    def close(self) -> None: ...
