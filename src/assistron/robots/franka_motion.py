"""How one filtered command becomes one franky motion: the two executions of
``--robot franka:HOST`` (``?execution=``), chosen by the policy's declared action space.

* ``velocity`` -- a :class:`franky.JointVelocityMotion` of the command (rad/s) lasting
  ``hold_s`` (two control periods): when no new command replaces it, the motion ends and franky
  brakes within the dynamics limits. The arm moves at the commanded velocity.
* ``position`` -- DROID's execution (``droid/franka/robot.py`` ``update_joints`` with
  ``velocity=True``): the command becomes a joint *position target* one control period of it
  ahead, ``q + v * dt``; for a DROID action at speed 1 that is DROID's ``q + 0.2 * v`` (``v``
  after DROID's max-norm rule, :mod:`assistron.core.action_space`). franky reaches the target with
  a :class:`franky.JointWaypointMotion` that arrives there moving at ``v`` (the step's velocity
  as feed-forward, so consecutive targets join into one motion) and then holds it; the next
  tick's target replaces it. When commands stop, the arm stops at the last target (after an
  overshoot of at most ``v^2 / 2a``, within the dynamics limits), whatever stalled.

  ``q`` is, by default (``?target_from=desired``), the joint position the arm's controller is
  tracking (franky's ``q_d``); ``?target_from=measured`` takes the measured joints, DROID's
  literal rule (Polymetis' ``get_joint_positions``). On a physical FR3 the two differ by the
  internal controller's tracking error. On franky-sim they do not: its joint position
  controller (a PD without velocity feed-forward) trails the commanded position by about 0.1 s
  of the arm's speed, more than a DROID step, so targets from the measured joints moved the
  recorded DROID chunk 15-26% of the way (``benchmarks/results/robot.json``). DROID itself
  tracks the target with a Polymetis joint + Cartesian impedance controller; franky's
  ``JointImpedanceTrackingMotion`` with DROID's gains barely moves franky-sim's arm (its joint
  friction exceeds DROID's spring force at one step's error), and a torque motion is not
  rate-limited by the dynamics factor, so the controller here is the FR3's joint position
  interface.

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
