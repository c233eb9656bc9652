"""How one filtered command becomes one franky motion: the two executions of
``--robot franka:HOST`` (``?execution=``), chosen by the policy's declared action space.

* ``velocity`` -- a :class:`franky.JointVelocityMotion` of the command (rad/s) lasting
  ``hold_s`` (two control periods): when no new command replaces it, the motion ends and franky
  brakes within the dynamics limits. The arm moves at the commanded velocity.
* ``position`` -- DROID's execution (``droid/franka/robot.py`` ``update_joints`` with
  ``velocity=True``): the command becomes a joint *position target*, the measured joints plus
  one control period of it, ``q + v * dt``; for a DROID action at speed 1 that is DROID's
  ``q + 0.2 * v`` (``v`` after DROID's max-norm rule, :mod:`assistron.action_space`). franky
  reaches the target with a :class:`franky.JointMotion` (time-optimal within the dynamics
  limits) and holds it; the next tick's target replaces it. DROID tracks the target with a
  Polymetis joint + Cartesian impedance controller instead; franky's own
  ``JointImpedanceTrackingMotion`` with DROID's gains barely moves franky-sim's arm (its
  joint friction exceeds DROID's spring force at one step's error), and a torque motion is
  not rate-limited by the dynamics factor, so the controller here is the FR3's joint position
  interface. When commands stop, the arm stops at the last target: at most one step of the
  last command ahead of where it was, whatever stalled.

Zero commands are a stop motion in both (franky brakes within the dynamics limits); the type of
motion never changes within a run (franky refuses a velocity motion while a position motion
runs, and the reverse).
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
        if self.name == "velocity":
            ms = max(1, round(1e3 * hold_s))
            return fr.JointVelocityMotion(velocity, duration=fr.Duration(ms))
        return fr.JointMotion(position_target(q, velocity, dt), return_when_finished=False)

    def stop(self, fr: Any, dof: int):
        if self.name == "velocity":
            return fr.JointVelocityMotion(np.zeros(dof), duration=fr.Duration(STOP_MS))
        return fr.JointStopMotion()


EXECUTION_NAMES = ("velocity", "position")
_EXECUTIONS = {n: Execution(n) for n in EXECUTION_NAMES}


def get_execution(name: str) -> Execution:
    """The execution ``name`` (``velocity`` or ``position``)."""
    return _EXECUTIONS[name]
