"""The scripted expert started from any state (DAgger labels, issue 22).

:func:`assistron.sim.expert.solve` plans a sub-task from its beginning: from a state a person
left half done it would first open the gripper and go back to the hover point. A
:class:`ResumingExpert` plans from where things are:

* an approach way-point the hand is already past is skipped (the hand above the target,
  lower than the way-point and roughly oriented), as the simulated users' planner does;
* an object already in the fingers is not picked again: the gripper stays closed and the
  routine goes on from the lift, keeping the hand's orientation;
* a drawer handle already in the fingers is pulled, released and left.

:func:`resume` yields the steps (step the env in between, as with ``solve``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from assistron.kinematics import rotation_error
from assistron.sim import scene as S
from assistron.sim import tasks as T
from assistron.sim.expert import Expert, ExpertConfig, ExpertStep, ObjectAbsent
from assistron.sim.subtasks import get_subtask

DRAWER_TARGET_M = 0.16
"""The opening the expert pulls the drawer to (``subtasks.open_drawer_routine``)."""


def held_object(env: Any) -> str | None:
    """The object (or ``"drawer"`` for its handle) in the closed fingers now, else None."""
    if float(env.data.ctrl[7]) < 0.5:
        return None
    touched = T.finger_contacts(env.model, env.data)
    for name in (*S.OBJECT_NAMES, "drawer"):
        if name in touched:
            return name
    return None


class ResumingExpert(Expert):
    """The scripted expert that picks up from the current state (see the module docstring)."""

    def __init__(self, env: Any, cfg: ExpertConfig | None = None, held: str | None = None):
        super().__init__(env, cfg)
        self.held = held
        self.gripper = 1.0 if held else 0.0

    def move(self, subtask, phase, target, rot, speed=None, tol=None, timeout=None):
        inner = super().move(subtask, phase, target, rot, speed, tol, timeout)
        if phase != "approach":
            yield from inner
            return
        for step in inner:
            p, r = self.ik.tcp()
            goal = np.asarray(target() if callable(target) else target, float)
            side = float(np.linalg.norm(p[:2] - goal[:2]))
            err = float(np.linalg.norm(rotation_error(rot, r)))
            if side < 0.04 and p[2] < goal[2] and err < 3 * self.cfg.rot_tol:
                return
            yield step

    def pick(self, subtask: str, name: str, yaw: float, offset: np.ndarray | None = None):
        if self.held != name:
            yield from super().pick(subtask, name, yaw, offset)
            return
        _, rot = self.ik.tcp()
        self.gripper = 1.0
        self.grasp_yaw = float(np.arctan2(rot[1, 1], rot[0, 1]) - np.pi / 2)
        self.held = None  # from here on the routine runs as planned
        p, _ = self.ik.tcp()
        lift = np.array([p[0], p[1], max(p[2], self.cfg.carry_z)])
        yield from self.move(subtask, "lift", lift, rot.copy(), speed=0.15)


def _pull_held_drawer(ex: ResumingExpert, subtask: str) -> Iterator[ExpertStep]:
    """The tail of the drawer routine with the handle already in the fingers."""
    from assistron.kinematics import top_down

    m, d = ex.env.model, ex.env.data
    rot = top_down(0.0)
    ex.gripper = 1.0
    start = d.site_xpos[m.site("handle").id].copy()
    goal = start - np.array([DRAWER_TARGET_M - T.drawer_opening(m, d), 0.0, 0.0])
    yield from ex.move(subtask, "pull", goal, rot, speed=0.1, tol=0.008, timeout=150)
    yield from ex.hold_gripper(subtask, "release", 0.0, rot)
    p, _ = ex.ik.tcp()
    yield from ex.move(subtask, "retreat", p + np.array([-0.04, 0.0, 0.12]), rot)


def resume(env: Any, subtask: str, cfg: ExpertConfig | None = None) -> Iterator[ExpertStep]:
    """Expert steps for ``subtask`` from the env's current state (see the module docstring)."""
    env = getattr(env, "unwrapped", env)
    held = held_object(env)
    ex = ResumingExpert(env, cfg, held)
    drawer_first = subtask == "grape_in_drawer" and T.drawer_opening(env.model, env.data) < 0.13
    if held == "drawer" and (subtask == "open_drawer" or drawer_first):
        yield from _pull_held_drawer(ex, subtask)
        if subtask == "open_drawer":
            return
        ex.held = None
    try:
        yield from get_subtask(subtask).routine(ex, subtask)
    except ObjectAbsent:
        return
