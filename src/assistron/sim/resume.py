"""The scripted expert started from any state (DAgger labels).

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

from assistron.sim import objects, routines, tasks
from assistron.sim.expert import Expert, ExpertConfig, ExpertStep, ObjectAbsent
from assistron.sim.subtasks import get_subtask

DRAWER_TARGET_M = tasks.DRAWER_PULL_M
"""The opening the expert pulls the drawer to (``routines.open_drawer_routine``)."""


def held_object(env: Any) -> str | None:
    """The object (or ``"drawer"`` for its handle) in the closed fingers now, else None."""
    if float(env.data.ctrl[7]) < 0.5:
        return None
    touched = tasks.finger_contacts(env.model, env.data)
    for name in (*objects.object_names(objects.OBJECT), "drawer"):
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
        yield from self.until_passed(inner, target, rot)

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


def resume(env: Any, subtask: str, cfg: ExpertConfig | None = None) -> Iterator[ExpertStep]:
    """Expert steps for ``subtask`` from the env's current state (see the module docstring)."""
    env = getattr(env, "unwrapped", env)
    held = held_object(env)
    ex = ResumingExpert(env, cfg, held)
    drawer_first = subtask == "grape_in_drawer" and not tasks.open_drawer(
        env.model, env.data, tasks.task_config(env)
    )
    if held == "drawer" and (subtask == "open_drawer" or drawer_first):
        ex.gripper = 1.0
        yield from routines.pull_drawer(ex, subtask, DRAWER_TARGET_M)
        if subtask == "open_drawer":
            return
        ex.held = None
    try:
        yield from get_subtask(subtask).routine(ex, subtask)
    except ObjectAbsent:
        return
