"""The scripted expert's routine for each of the paper's sub-tasks (Sec. 5.1).

A routine ``(expert, subtask)`` is a generator of expert steps: it drives the motion primitives
of :class:`assistron.sim.expert.Expert` (step the env between items). The sub-task registry
(:mod:`assistron.sim.subtasks`) holds each sub-task's routine, and the expert module reads that
registry, so the routines see the expert only through :class:`Primitives`, the part of it they
use: the import graph stays acyclic (``routines`` <- ``subtasks`` <- ``expert``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any, Protocol

import numpy as np

from assistron.core.kinematics import axis_angle, top_down, up_by, wrap_half_turn, yaw_of_quat
from assistron.sim import objects, tasks

Steps = Iterator[Any]
"""Expert steps (:class:`assistron.sim.expert.ExpertStep`)."""


class Primitives(Protocol):
    """What a routine uses of :class:`assistron.sim.expert.Expert` (see there for each one)."""

    env: Any
    cfg: Any
    ik: Any
    gripper: float
    grasp_yaw: float
    focus: str | None
    last_ik_residual: float

    def move(
        self,
        subtask: str,
        phase: str,
        target: Any,
        rot: np.ndarray,
        speed: float | None = None,
        tol: float | None = None,
        timeout: int | None = None,
    ) -> Steps: ...
    def move_joints(
        self, subtask: str, phase: str, q_goal: np.ndarray, *, speed: float = ..., timeout: int
    ) -> Steps: ...
    def hold_gripper(self, subtask: str, phase: str, value: float, rot: np.ndarray) -> Steps: ...
    def hold_gripper_joint(
        self, subtask: str, phase: str, value: float, q: np.ndarray
    ) -> Steps: ...
    def best_yaw(self, yaw: float) -> float: ...
    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]: ...
    def clearest_yaw(self, name: str, candidates: tuple[float, ...]) -> float: ...
    def pick(
        self, subtask: str, name: str, yaw: float, offset: np.ndarray | None = None
    ) -> Steps: ...
    def place(
        self, subtask: str, target: np.ndarray, rot: np.ndarray, release_z: float
    ) -> Steps: ...
    def carry_over(self, subtask: str, target: np.ndarray, rot: np.ndarray) -> Steps: ...
    def lower_and_release(
        self, subtask: str, target: np.ndarray, rot: np.ndarray, release_z: float
    ) -> Steps: ...


def open_drawer_routine(
    ex: Primitives, subtask: str = "open_drawer", opening: float = tasks.DRAWER_PULL_M
):
    """Grasp the handle from above (fingers straddling the bar) and pull along the slide."""
    m, d, c = ex.env.model, ex.env.data, ex.cfg
    ex.focus = "drawer"
    hid = m.site("handle").id
    rot = top_down(0.0)  # finger travel along world y, on either side of the vertical bar
    handle = d.site_xpos[hid].copy()
    ex.gripper = 0.0
    yield from ex.move(subtask, "approach", handle + up_by(c.hover), rot)
    ex.gripper = 0.0
    yield from ex.move(
        subtask,
        "descend",
        lambda: d.site_xpos[hid] + up_by(0.005),
        rot,
        speed=c.slow_speed,
        tol=0.004,
    )
    yield from ex.hold_gripper(subtask, "grasp", 1.0, rot)
    yield from pull_drawer(ex, subtask, opening)


def pull_drawer(ex: Primitives, subtask: str, opening: float = tasks.DRAWER_PULL_M):
    """With the handle in the fingers: pull the drawer open to ``opening`` along its slide,
    let go and back away (the end of :func:`open_drawer_routine`).

    Both way-points are the drawer's, read when the hand goes there: the pull's goal is where
    the handle sits at ``opening``, the retreat's a point 4 cm in front of the handle and
    12.5 cm above it (so a hand or a drawer someone else moved leaves no stale goal)."""
    m, d = ex.env.model, ex.env.data
    rot = top_down(0.0)
    hid = m.site("handle").id
    yield from ex.move(
        subtask,
        "pull",
        lambda: handle_at(m, d, hid, opening),
        rot,
        speed=0.1,
        tol=0.008,
        timeout=150,
    )
    yield from ex.hold_gripper(subtask, "release", 0.0, rot)
    yield from ex.move(subtask, "retreat", lambda: d.site_xpos[hid] + RETREAT_FROM_HANDLE, rot)


RETREAT_FROM_HANDLE = np.array([-0.04, 0.0, 0.125])
"""Where a hand backs away to from a released drawer handle (m, world frame)."""


def handle_at(model: Any, data: Any, site: int, opening: float) -> np.ndarray:
    """Where the drawer's handle (site ``site``) is with the drawer at ``opening`` (m): along
    the slide (world -x opens it) from where it is now."""
    now = tasks.drawer_opening(model, data)
    return data.site_xpos[site] - np.array([opening - now, 0.0, 0.0])


def grape_in_drawer_routine(ex: Primitives, subtask: str = "grape_in_drawer"):
    """Open the drawer unless it is open enough, pick the grape (a clear grasp yaw), carry it
    over the drawer and drop it in.

    The drawer is judged again (:func:`tasks.open_drawer`) before the grape is carried over it
    and before it goes down: a drawer shut meanwhile (by someone else) has the grape set back
    down where it was picked, and the plan ends there (a person starts it over, drawer first).
    """
    m, d = ex.env.model, ex.env.data
    cfg = tasks.task_config(ex.env)
    if not tasks.open_drawer(m, d, cfg):
        yield from open_drawer_routine(ex, subtask)
    # finger travel along x keeps the hand's width away from the (open) drawer's side wall;
    # turn it where that brings a fingertip onto a neighbouring object
    grape, _ = ex.pose("grape")
    cab = ex.pose("cabinet")[0]
    options = (math.pi / 2, math.pi / 3, 2 * math.pi / 3)
    if abs(grape[1] - cab[1]) > objects.CAB_WIDTH / 2 + 0.15:  # hand width clear of the drawer
        options = (*options, 0.0)
    yaw = ex.clearest_yaw("grape", options)
    yield from ex.pick(subtask, "grape", yaw)
    rot = top_down(ex.grasp_yaw)
    back = (grape, max(float(grape[2]), ex.cfg.grasp_z_min) + 0.01)  # where it was picked
    if not tasks.open_drawer(m, d, cfg):
        yield from ex.place(subtask, back[0], rot, release_z=back[1])
        return
    target = drawer_drop_point(m, d)
    yield from ex.carry_over(subtask, target, rot)
    if not tasks.open_drawer(m, d, cfg):
        yield from ex.place(subtask, back[0], rot, release_z=back[1])
        return
    yield from ex.lower_and_release(subtask, drawer_drop_point(m, d), rot, release_z=0.09)


def drawer_drop_point(model: Any, data: Any) -> np.ndarray:
    """The middle of the drawer's open part (between its front wall and the cabinet's front),
    on the drawer's centre line: where the grape is dropped."""
    front = data.xpos[model.body("drawer").id]
    cab = data.xpos[model.body("cabinet").id]
    exposed = (front[0] + objects.DRAWER_WALL, cab[0] - objects.CAB_DEPTH / 2)
    return np.array([0.5 * sum(exposed), cab[1], 0.0])


def avocado_in_box_routine(ex: Primitives, subtask: str = "avocado_in_box"):
    """Pick the avocado across its short axis and drop it in the box."""
    _, quat = ex.pose("avocado")
    yaw = wrap_half_turn(yaw_of_quat(quat))  # close across the short (body y) axis
    yield from ex.pick(subtask, "avocado", yaw)
    box = ex.pose("box")[0]
    yield from ex.place(subtask, box, top_down(ex.grasp_yaw), release_z=0.12)


def insert_upright(
    ex: Primitives,
    subtask: str,
    name: str,
    cup: str,
    grip_offset: float,
    below: float,
    half_length: float,
) -> Steps:
    """Grasp a long object off-centre, turn it upright over ``cup`` and lower it in.

    Top-down grasp across the long axis, lift, yaw so the short end points away from the
    robot, pitch the hand by 90 degrees about the finger-travel axis (the short end goes up,
    the approach axis points outward), then descend into the cup and release.
    """
    c = ex.cfg
    _, quat = ex.pose(name)
    psi = yaw_of_quat(quat)
    axis = np.array([-math.sin(psi), math.cos(psi), 0.0])  # long axis (body y)
    yaw0 = ex.best_yaw(psi + math.pi / 2)  # close across the long axis
    x0 = top_down(yaw0)[:, 0]
    cup_pos = ex.pose(cup)[0]
    u = np.array([cup_pos[0], cup_pos[1], 0.0])
    u /= np.linalg.norm(u)  # outward (away from the robot base) at the cup
    _, r_now = ex.ik.tcp()
    d0 = yaw0 - math.atan2(r_now[1, 0], r_now[0, 0])
    q7_grasp = float(ex.env.data.qpos[ex.ik.qadr][6]) - d0
    best = None
    for sgn in (1.0, -1.0):  # grasp offset toward +axis or -axis: that end stays short/up
        s = 1.0 if x0 @ (sgn * axis) > 0 else -1.0
        yaw1 = math.atan2(s * u[1], s * u[0])
        delta = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
        score = abs(q7_grasp - delta)  # keep joint 7 mid-range through the turn
        if best is None or score < best[0]:
            best = (score, delta, sgn)
    _, delta, sgn = best
    s_end = 1.0 if x0 @ (sgn * axis) > 0 else -1.0  # short end along +-tcp x
    yaw1 = yaw0 + delta
    r1 = top_down(yaw1)
    # pitch about the finger-travel axis, signed so that the approach axis tilts outward
    theta = c.upright_pitch * float(np.sign(np.cross(r1[:, 1], r1[:, 2]) @ u) or 1.0)
    r_final = axis_angle(r1[:, 1], theta) @ r1
    x_f = s_end * r_final[:, 0]  # object axis toward its short end (tilted up)
    yield from ex.pick(subtask, name, yaw0, offset=sgn * grip_offset * axis)
    p, _ = ex.ik.tcp()
    yield from ex.move(subtask, "transport", [p[0], p[1], c.carry_z], r1, speed=0.15, timeout=150)
    pre = cup_pos - 0.08 * u
    yield from ex.move(subtask, "transport", [pre[0], pre[1], 0.28], r1, timeout=200)
    # The tilted hand works near joint 6's limit, where the Cartesian servo drifts: go through
    # limit-respecting IK waypoints in joint space instead.
    tcp_xy = cup_pos[:2] + (below - half_length) * x_f[:2]  # object's middle over the cup
    release_z = 0.008 + c.insert_clearance + below * x_f[2]
    seed = ex.env.data.qpos[ex.ik.qadr].copy()
    seed[5] += abs(theta)  # the outward pitch is mostly joint 6
    waypoints = [("transport", np.array([pre[0], pre[1], 0.28]))]
    for z in np.linspace(0.26, release_z, 4):
        phase = "transport" if z == 0.26 else "insert"
        waypoints.append((phase, np.array([tcp_xy[0], tcp_xy[1], z])))
    qs = []
    for phase, point in waypoints:
        q_goal, res = ex.ik.solve_pose(point, r_final, seed)
        ex.last_ik_residual = max(ex.last_ik_residual, res)
        qs.append(q_goal)
        seed = q_goal
        yield from ex.move_joints(
            subtask, phase, q_goal, speed=0.6 if phase == "insert" else 0.8, timeout=150
        )
    yield from ex.hold_gripper_joint(subtask, "release", 0.0, qs[-1])
    for q_goal in reversed(qs[:-1]):
        yield from ex.move_joints(subtask, "retreat", q_goal, timeout=100)
    yield from ex.move(subtask, "retreat", [pre[0] - 0.1, pre[1], 0.3], r1, timeout=150)


def marker_in_red_cup_routine(ex: Primitives, subtask: str = "marker_in_red_cup"):
    """Grasp the marker off-centre, turn it upright over the red cup, lower it in."""
    sc = ex.env.config.scene
    off = 0.035
    half = sc.marker_half_length + sc.marker_radius
    yield from insert_upright(
        ex, subtask, "marker", "red_cup", off, below=half + off, half_length=half
    )


def toothpaste_in_blue_cup_routine(ex: Primitives, subtask: str = "toothpaste_in_blue_cup"):
    """Grasp the toothpaste off-centre, turn it upright over the blue cup, lower it in."""
    sc = ex.env.config.scene
    off = 0.04
    half = sc.toothpaste_half[0]
    yield from insert_upright(
        ex, subtask, "toothpaste", "blue_cup", off, below=half + off, half_length=half
    )
