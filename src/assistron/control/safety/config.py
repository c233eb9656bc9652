"""The limits of one robot (:class:`SafetyConfig`) and what the filter returns
(:class:`SafeCommand`, its :class:`Violation` list)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from assistron.core.interfaces import RobotSpec
from assistron.core.robot_specs import PANDA
from assistron.errors import ConfigError


def _vec(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1:
        raise ConfigError(f"{name} must be 1-D, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of one robot. Vectors have length ``dof``; the command has ``dof + 1`` entries.

    The workspace box bounds the TCP in the robot base frame (metres). The default is a generous
    table-top box for a Panda on a table (z = 0 at the base): set it per cell.
    """

    velocity_limits: tuple[float, ...] = PANDA.velocity_limits
    velocity_scale: float = 0.5
    acceleration_limits: tuple[float, ...] = PANDA.acceleration_limits
    acceleration_scale: float = 1.0
    position_lower: tuple[float, ...] = PANDA.position_lower
    position_upper: tuple[float, ...] = PANDA.position_upper
    position_margin: float = 0.05
    workspace_lower: tuple[float, float, float] = PANDA.workspace_lower
    workspace_upper: tuple[float, float, float] = PANDA.workspace_upper
    dt: float = 1.0 / 15.0
    watchdog_periods: float = 2.0

    def __post_init__(self) -> None:
        vel = _vec("velocity_limits", self.velocity_limits)
        acc = _vec("acceleration_limits", self.acceleration_limits)
        lo = _vec("position_lower", self.position_lower)
        hi = _vec("position_upper", self.position_upper)
        n = vel.size
        for name, arr in (
            ("acceleration_limits", acc),
            ("position_lower", lo),
            ("position_upper", hi),
        ):
            if arr.size != n:
                raise ConfigError(f"{name} must have {n} entries (dof), got {arr.size}")
        if n == 0:
            raise ConfigError("velocity_limits must not be empty")
        if not (np.all(np.isfinite(vel)) and np.all(vel > 0)):
            raise ConfigError("velocity_limits must be finite and > 0")
        if not (np.all(np.isfinite(acc)) and np.all(acc > 0)):
            raise ConfigError("acceleration_limits must be finite and > 0")
        if not (0 < self.velocity_scale <= 1):
            raise ConfigError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        if not (0 < self.acceleration_scale <= 1):
            raise ConfigError(
                f"acceleration_scale must be in (0, 1], got {self.acceleration_scale}"
            )
        if not (math.isfinite(self.position_margin) and self.position_margin >= 0):
            raise ConfigError(f"position_margin must be >= 0, got {self.position_margin}")
        if not np.all(hi - lo > 2 * self.position_margin):
            raise ConfigError("position_upper - position_lower must exceed 2 * position_margin")
        wlo = _vec("workspace_lower", self.workspace_lower)
        whi = _vec("workspace_upper", self.workspace_upper)
        if wlo.size != 3 or whi.size != 3 or not np.all(whi > wlo):
            raise ConfigError("workspace_lower/upper must be 3-vectors with lower < upper")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt must be > 0, got {self.dt}")
        if not (self.watchdog_periods > 0):
            raise ConfigError(f"watchdog_periods must be > 0, got {self.watchdog_periods}")

    @classmethod
    def for_robot(cls, spec: RobotSpec, **overrides: Any) -> SafetyConfig:
        """The limits of ``spec``'s arm (joint ranges, velocity and acceleration limits, the
        workspace box, the control period), with ``overrides`` (e.g. ``velocity_scale``)."""
        base = cls(
            velocity_limits=spec.velocity_limits,
            acceleration_limits=spec.acceleration_limits,
            position_lower=spec.position_lower,
            position_upper=spec.position_upper,
            workspace_lower=spec.workspace_lower,
            workspace_upper=spec.workspace_upper,
            dt=spec.dt,
        )
        return replace(base, **overrides) if overrides else base

    @property
    def dof(self) -> int:
        return len(self.velocity_limits)

    @property
    def vmax(self) -> np.ndarray:
        """Effective velocity limits (rad/s)."""
        return np.asarray(self.velocity_limits, dtype=float) * self.velocity_scale

    @property
    def amax(self) -> np.ndarray:
        """Effective acceleration limits (rad/s^2)."""
        return np.asarray(self.acceleration_limits, dtype=float) * self.acceleration_scale

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.position_lower, dtype=float)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.position_upper, dtype=float)


@dataclass(frozen=True)
class Violation:
    """One rule that changed the command. ``joint`` is 0-based (None: whole command)."""

    # estop | nonfinite | stale | workspace | position | velocity | acceleration | gripper
    # | position_over_acceleration | velocity_over_acceleration
    kind: str
    message: str
    joint: int | None = None


@dataclass(frozen=True)
class SafeCommand:
    """The command to send (``dof`` velocities + gripper) and what was changed."""

    command: np.ndarray
    violations: list[Violation] = field(default_factory=list)
    stopped: bool = False  # zero velocity because of a stop event (e-stop, NaN, watchdog)

    @property
    def velocity(self) -> np.ndarray:
        return self.command[:-1]

    @property
    def gripper(self) -> float:
        return float(self.command[-1])

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def reasons(self) -> list[str]:
        return [v.message for v in self.violations]

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command.tolist(),
            "stopped": self.stopped,
            "violations": [
                {"kind": v.kind, "joint": v.joint, "message": v.message} for v in self.violations
            ],
        }
