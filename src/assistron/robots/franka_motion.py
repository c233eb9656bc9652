"""How one filtered command becomes one franky motion: the two executions of
``--robot franka:HOST`` (``?execution=``), chosen by the policy's declared action space.

* ``velocity`` -- a :class:`franky.JointVelocityMotion` of the command (rad/s) lasting
  ``hold_s`` (two control periods); when no new command replaces it, franky brakes.
* ``position`` -- DROID's execution: the command becomes a joint position target ``q + v * dt``
  (one control period ahead), reached by a :class:`franky.JointWaypointMotion` arriving at ``v``
  and then held; ``q`` is the tracked ``q_d`` (``?target_from=desired``, default) or the
  measured joints (``?target_from=measured``, DROID's literal rule).

Zero commands are a stop motion in both; the type of motion never changes within a run (franky
refuses a velocity motion while a position motion runs, and the reverse). Why, with the
measurements on franky-sim: ``docs/decisions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["EXECUTION_NAMES", "Execution", "get_execution", "position_target"]

STOP_MS = 200
"""A velocity stop motion's length: longer than franky needs to brake from the fastest
command the safety filter allows at the default dynamics factor."""


def position_target(q: np.ndarray, velocity: np.ndarray, dt: float) -> np.ndarray:
    """DROID's joint position target: the measured joints ``q`` moved by one control period
    ``dt`` of ``velocity`` (rad/s). At 15 Hz and a DROID action ``v`` (1.0 = 3 rad/s) this is
    ``q + 0.2 * v``, DROID's ``joint_velocity_to_delta`` added to the joint positions."""
    return np.asarray(q, dtype=np.float64) + dt * np.asarray(velocity, dtype=np.float64)


@dataclass(frozen=True)
class Execution:
    """One way to execute a command (module docstring): ``motion`` for a non-zero command,
    ``stop`` for braking now."""

    name: str

    def motion(self, fr: Any, q: np.ndarray, velocity: np.ndarray, hold_s: float, dt: float):
        """The motion of a non-zero ``velocity`` (rad/s) from joints ``q`` (position: the
        base of the target), valid ``hold_s`` (velocity) or one period ``dt`` ahead."""
        if self.name == "velocity":
            ms = max(1, round(1e3 * hold_s))
            return fr.JointVelocityMotion(velocity, duration=fr.Duration(ms))
        target = fr.JointState(position_target(q, velocity, dt), np.asarray(velocity, float))
        return fr.JointWaypointMotion([fr.JointWaypoint(target)], return_when_finished=False)

    def stop(self, fr: Any, dof: int):
        if self.name == "velocity":
            return fr.JointVelocityMotion(np.zeros(dof), duration=fr.Duration(STOP_MS))
        return fr.JointStopMotion()


EXECUTION_NAMES = ("velocity", "position")
_EXECUTIONS = {n: Execution(n) for n in EXECUTION_NAMES}


def get_execution(name: str) -> Execution:
    """The execution ``name`` (``velocity`` or ``position``)."""
    return _EXECUTIONS[name]
