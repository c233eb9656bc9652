"""The ``?key=value`` options of ``--robot franka:HOST`` (:class:`FrankaOptions`) and the arm's
spec under franky's dynamics factor (:func:`dynamics_spec`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import metadata
from typing import Literal

from assistron.core.interfaces import RobotSpec
from assistron.core.robot_specs import get_robot_spec
from assistron.errors import ConfigError
from assistron.util.options import parse_options

__all__ = ["EXECUTIONS", "FrankaOptions", "dynamics_spec", "franky_speaks_panda"]

EXECUTIONS = ("auto", "velocity", "position")
"""``?execution=``: ``velocity`` (a joint velocity motion per tick), ``position`` (DROID's: a
joint position target, the measured joints + one step of the command), ``auto`` (the one the
policy's action space declares; velocity without a policy)."""


def franky_speaks_panda() -> bool:
    """Whether the installed franky-control's libfranka talks to a Panda's robot server:
    franky-control 2.x bundles libfranka 0.21, which speaks to FR3 robot servers only."""
    try:
        version = metadata.version("franky-control")
    except metadata.PackageNotFoundError:  # pragma: no cover - a dependency of the project
        return False
    return int(version.split(".")[0]) < 2


@dataclass(frozen=True)
class FrankaOptions:
    """The ``?key=value`` options of ``--robot franka:HOST`` (see :mod:`.registry`):
    ``state_age`` is the longest the controller's clock may stand still before the loop holds
    the arm (s); ``homing`` homes the Franka Hand at connect; ``target_from``: the joints a
    position target starts from (:mod:`.franka_motion`)."""

    arm: str = "fr3"
    dynamics: float = 0.2
    realtime: Literal["ignore", "enforce"] = "ignore"
    gripper: bool = True
    homing: bool = True
    torque: float = 20.0
    force: float = 30.0
    grasp_force: float = 20.0
    gripper_speed: float = 0.1
    camera_age: float = 0.2
    state_age: float = 0.1
    execution: Literal["auto", "velocity", "position"] = "auto"
    target_from: Literal["desired", "measured"] = "desired"

    def __post_init__(self) -> None:
        get_robot_spec(self.arm)  # a known arm, or the error lists them
        if self.arm == "panda" and not franky_speaks_panda():
            raise ConfigError(
                "?arm=panda: franky-control 2.x (libfranka 0.21) talks to FR3 robot servers "
                "only, so it cannot drive a Panda; install franky's wheels for the Panda's "
                "server version (franky's FAQ: server version mismatch), or use ?arm=fr3"
            )
        if not 0 < self.dynamics <= 1:
            raise ConfigError(
                f"dynamics (franky's relative dynamics factor) must be in (0, 1]; "
                f"got {self.dynamics} (0.1-0.2 for first runs)"
            )
        if self.realtime not in ("ignore", "enforce"):
            raise ConfigError(f"realtime must be ignore or enforce; got {self.realtime!r}")
        if self.execution not in EXECUTIONS:
            raise ConfigError(
                f"execution must be one of {', '.join(EXECUTIONS)}; got {self.execution!r}"
            )
        if self.target_from not in ("desired", "measured"):
            raise ConfigError(
                f"target_from must be desired (the joints the controller tracks) or measured "
                f"(DROID's literal rule); got {self.target_from!r}"
            )
        for name in ("torque", "force", "grasp_force", "gripper_speed", "camera_age", "state_age"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"franka option {name} must be > 0; got {value}")

    @classmethod
    def parse(cls, options: Mapping[str, str]) -> FrankaOptions:
        """The options of a ``franka:HOST?...`` spec, by the fields' types."""
        return parse_options(cls, options, "franka option")


def dynamics_spec(spec: RobotSpec, factor: float) -> RobotSpec:
    """``spec`` as the arm moves under franky's relative dynamics ``factor``: franky scales the
    velocity, acceleration and jerk limits of every motion by it, so the loop's safety filter
    (which takes its limits from the robot's spec, then applies its own assistive half speed)
    never commands more than the arm will execute, and the log records what it did."""
    return replace(
        spec,
        velocity_limits=tuple(factor * x for x in spec.velocity_limits),
        acceleration_limits=tuple(factor * x for x in spec.acceleration_limits),
        jerk_limits=tuple(factor * x for x in spec.jerk_limits),
        description=f"{spec.description}; dynamics factor {factor:g}",
    )
