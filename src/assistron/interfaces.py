"""The seams of Assistron: small protocols and value types at the bottom of the import graph.

Everything above talks through these (``docs/architecture.md``):

* :class:`ChunkPolicy` -- a VLA that plans an action chunk, optionally fused with the user's
  command (:class:`Guidance`); it owns its :class:`ActionLayout` and its normalization. The
  embedded stand-in, LeRobot flow-matching policies and a remote policy server implement it.
* :class:`Detector` -- ``p_it`` from the wrist image.
* :class:`UserInterface` -> :class:`UserInput` -- a person at a device, or a simulated user.
* :class:`Mode` -- the control mode of Algorithm 1, logged every tick.

This module imports only :mod:`assistron.errors`, :mod:`assistron.action_space` and numpy (torch
for type hints), so any layer may depend on it.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from assistron.action_space import DEFAULT_ACTION_SPACE, check_speed, get_action_space
from assistron.errors import ConfigError, PolicyOutputError

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = [
    "ActionLayout",
    "ChunkPolicy",
    "ChunkRequest",
    "Detector",
    "Guidance",
    "Mode",
    "UserInput",
    "UserInterface",
    "check_chunk",
]

ARM_DOF = 7
"""Joint velocities at the front of every executed action (DROID); the gripper follows."""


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

    ``action_space``: the unit of the *model's* actions (:mod:`assistron.action_space`:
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
        if self.horizon < 1 or self.executed_dims < 1 or self.action_dim < self.executed_dims:
            raise ValueError(
                f"invalid action layout {self}: need horizon >= 1 and "
                "1 <= executed_dims <= action_dim"
            )
        if self.executed_dims < ARM_DOF + 1:
            raise ValueError(
                f"invalid action layout {self}: Assistron executes {ARM_DOF} joint velocities "
                "and a gripper, so executed_dims must be >= 8"
            )
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"invalid action layout {self}: fps must be positive")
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
    ``blender``: the registered fusion (:mod:`assistron.blenders`: posterior, linear,
    diffusion, direct) with its ``params`` (posterior: ``jacobian`` "identity" | "vjp",
    ``max_weight``; linear: ``alpha``; diffusion: ``gamma``).
    """

    qd: np.ndarray
    variance: float | np.ndarray = 0.005
    gripper: float | None = None
    gripper_variance: float = 0.01
    blender: str = "posterior"
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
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
    """

    observation: Mapping[str, Any]
    prompt: str
    guidance: Guidance | None = None
    num_steps: int = 10
    noise: torch.Tensor | None = None
    generator: torch.Generator | None = None

    def __post_init__(self) -> None:
        if int(self.num_steps) != self.num_steps or self.num_steps < 1:
            raise ValueError(f"num_steps must be a positive integer; got {self.num_steps}")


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
