"""Start poses, and moving an arm to one after the person says yes: ``assistron robot home
franka:HOST`` and ``assistron run --home``.

A named pose is ``droid`` (DROID's ``RobotEnv.reset_joints``, ``[0, -pi/5, 0, -4pi/5, 0, 3pi/5,
0]``: every DROID episode starts there, so a DROID-trained policy sees the scenes it was trained
on from there) or ``home`` (the arm spec's home, the teleop IK's posture); seven comma-separated
radians are a pose too. ``run --home`` takes the pose the policy's action space names (DROID's
for ``droid``) and the arm's home otherwise. The motion is one franky joint motion at a tenth of
the arm's limits (:data:`assistron.robots.franka.HOME_DYNAMICS` x the dynamics factor); the
person confirms first, seeing where the arm is, where it will go and the largest joint travel.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from assistron.core.action_space import DROID_START_POSE, get_action_space
from assistron.errors import ConfigError, UserError

__all__ = ["POSES", "confirm_and_home", "home_system", "policy_start_pose", "start_pose"]

_log = logging.getLogger(__name__)
POSES = ("droid", "home")


def start_pose(name: str, spec: Any) -> tuple[str, np.ndarray]:
    """``(label, joints)`` of a named pose or of ``Q1,...,Q7`` (radians) for the arm ``spec``."""
    text = str(name).strip()
    if text == "droid":
        return "DROID's start pose", np.array(DROID_START_POSE)
    if text == "home":
        return f"the {spec.name}'s home", np.array(spec.home, dtype=np.float64)
    try:
        q = np.array([float(x) for x in text.split(",")])
    except ValueError:
        q = np.zeros(0)
    if q.shape != (spec.dof,):
        raise ConfigError(
            f"--pose {text!r}: name one of {', '.join(POSES)} or give {spec.dof} "
            "comma-separated joint positions in radians"
        )
    return "the given pose", q


def policy_start_pose(action_space: str | None) -> str:
    """The named pose a policy of ``action_space`` starts from (``home`` without one)."""
    pose = None if action_space is None else get_action_space(action_space).start_pose
    return "droid" if pose == DROID_START_POSE else "home"


def _question(label: str, q_now: Sequence[float], q_goal: np.ndarray, robot: Any) -> str:
    travel = float(np.max(np.abs(q_goal - np.asarray(q_now))))
    return (
        f"move the arm to {label} {np.round(q_goal, 3).tolist()} rad from "
        f"{np.round(q_now, 3).tolist()} (largest joint travel {travel:.2f} rad, at a tenth of "
        f"the {robot.spec.name}'s limits)? Keep the e-stop in reach. [y/N] "
    )


def confirm_and_home(
    robot: Any,
    pose: str,
    yes: bool = False,
    ask: Callable[[str], str] = input,
) -> np.ndarray:
    """Ask the person (unless ``yes``), then move ``robot`` to ``pose``; returns the joints
    reached. A robot without a :meth:`home` (the simulated table) is refused; so is a no."""
    home = getattr(robot, "home", None)
    if home is None:
        raise ConfigError(
            f"--home moves a real arm; the robot {robot.spec.name!r} starts each episode from "
            "its own start state"
        )
    label, q_goal = start_pose(pose, robot.spec)
    q_now = np.asarray(robot.reset().observation["joint_position"], dtype=np.float64)
    if not yes:
        try:
            answer = ask(_question(label, q_now, q_goal, robot))
        except EOFError:
            answer = ""
        if answer.strip().lower() not in ("y", "yes"):
            raise UserError("not homed: the arm did not move (answer y to move it, or --yes)")
    reached = home(q_goal)
    _log.info("the arm is at %s: %s rad", label, np.round(reached, 4).tolist())
    return reached


def home_system(system: Any, yes: bool = False) -> np.ndarray:
    """``assistron run --home``: ``system``'s robot to the start pose its policy's action space
    names (:func:`policy_start_pose`), after the person's yes; a refusal or a failure closes
    the system before it is raised."""
    policy = getattr(system, "policy", None)
    space = None if policy is None else policy.layout.action_space
    try:
        return confirm_and_home(system.robot, policy_start_pose(space), yes=yes)
    except BaseException:
        system.close()
        raise
