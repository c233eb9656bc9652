"""Geometric success predicates of the scene-recovery sub-tasks (paper Sec. 5.1).

Each predicate ``(model, data, cfg)`` reads only the MuJoCo state, so it can be checked on a
hand-placed scene as well as during an episode. The sub-tasks themselves (prompt, object,
expert routine, ...) are registered in :mod:`assistron.sim.subtasks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from assistron.sim import objects

DRAWER_OPEN_M = 0.10
"""Open enough (m): the drawer's success threshold, and the one opening every plan judges the
drawer by (the scripted expert's and the simulated person's grape plan open it first below it,
rung (d)'s prior waits for it). The scripted expert places the grape from this opening (12 of
12 scenes, docs/calibration.md)."""

DRAWER_PULL_M = 0.16
"""The opening a pull aims at (m): open enough with a margin, since a released drawer settles a
few millimetres back and a pull stops within a way-point's tolerance of its goal."""


@dataclass(frozen=True)
class TaskConfig:
    """Thresholds of the predicates (metres)."""

    drawer_open_threshold: float = DRAWER_OPEN_M
    rim_margin: float = 0.0  # object centre must be below the receptacle's rim + margin
    wall_margin: float = 0.0  # extra slack on the inner walls


def _body_pos(model, data, name: str) -> np.ndarray:
    return data.xpos[model.body(name).id]


def drawer_opening(model, data) -> float:
    """Current drawer opening (m) along its slide."""
    return float(data.qpos[model.jnt_qposadr[model.joint(objects.DRAWER_JOINT).id]])


def open_drawer(model, data, cfg: TaskConfig = TaskConfig()) -> bool:
    """Drawer pulled out beyond ``drawer_open_threshold`` (:data:`DRAWER_OPEN_M`): open enough,
    for the score and for every plan that needs the drawer open."""
    return drawer_opening(model, data) >= cfg.drawer_open_threshold


def task_config(env: Any) -> TaskConfig:
    """The thresholds ``env`` scores with (its ``config.tasks``; the defaults without one), so
    a plan judges "open enough" as the score does."""
    cfg = getattr(getattr(env, "config", None), "tasks", None)
    return cfg if isinstance(cfg, TaskConfig) else TaskConfig()


def point_in_drawer(model, data, p: np.ndarray, cfg: TaskConfig = TaskConfig()) -> bool:
    """Whether a world point lies inside the drawer's interior box (drawer frame)."""
    sid = model.site("drawer_interior").id
    local = data.site_xmat[sid].reshape(3, 3).T @ (p - data.site_xpos[sid])
    half = model.site_size[sid] + cfg.wall_margin
    return bool(np.all(np.abs(local) <= half + np.array([0, 0, cfg.rim_margin])))


def grape_in_drawer(model, data, cfg: TaskConfig = TaskConfig()) -> bool:
    """Grape centre inside the drawer's interior volume."""
    return point_in_drawer(model, data, _body_pos(model, data, "grape"), cfg)


def box_geometry(model) -> tuple[float, float]:
    """(inner half-width, wall height) of the box, read from the compiled model."""
    g = model.geom("box_wall_px").id
    return float(model.geom_pos[g][0] - model.geom_size[g][0]), float(2 * model.geom_size[g][2])


def cup_geometry(model, cup: str) -> tuple[float, float]:
    """(inner radius, wall height) of a cup, read from the compiled model."""
    g = model.geom(f"{cup}_wall0").id
    radial = float(np.hypot(*model.geom_pos[g][:2]))
    return radial - float(model.geom_size[g][0]), float(2 * model.geom_size[g][2])


def avocado_in_box(model, data, cfg: TaskConfig = TaskConfig()) -> bool:
    """Avocado centre inside the box's inner walls and below its rim."""
    inner, height = box_geometry(model)
    rel = _body_pos(model, data, "avocado") - _body_pos(model, data, "box")
    inner += cfg.wall_margin
    inside_walls = abs(rel[0]) <= inner and abs(rel[1]) <= inner
    return bool(inside_walls and 0.0 < rel[2] <= height + cfg.rim_margin)


def in_cup(model, data, obj: str, cup: str, cfg: TaskConfig = TaskConfig()) -> bool:
    """Object centre within the cup's inner radius and between its bottom and rim."""
    radius, height = cup_geometry(model, cup)
    rel = _body_pos(model, data, obj) - _body_pos(model, data, cup)
    radial = float(np.hypot(rel[0], rel[1]))
    return bool(radial <= radius + cfg.wall_margin and 0.0 < rel[2] <= height + cfg.rim_margin)


def marker_in_red_cup(model, data, cfg: TaskConfig = TaskConfig()) -> bool:
    """Marker pen inserted in the red cup."""
    return in_cup(model, data, "marker", "red_cup", cfg)


def toothpaste_in_blue_cup(model, data, cfg: TaskConfig = TaskConfig()) -> bool:
    """Toothpaste tube inserted in the blue cup."""
    return in_cup(model, data, "toothpaste", "blue_cup", cfg)


def finger_contacts(model, data) -> tuple[str, ...]:
    """Sorted names of bodies (objects, drawer, fixtures) touching either finger."""
    fingers = {model.body("panda0_leftfinger").id, model.body("panda0_rightfinger").id}
    touched: set[str] = set()
    for k in range(data.ncon):
        c = data.contact[k]
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if b1 in fingers and b2 not in fingers:
            touched.add(model.body(b2).name)
        elif b2 in fingers and b1 not in fingers:
            touched.add(model.body(b1).name)
    return tuple(sorted(touched))
