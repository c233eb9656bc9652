"""The things on the table as registered specs: fixtures, task objects, distractors (Sec. 5.1).

A :class:`SceneObject` holds everything the simulation needs to know about one thing on the
table: its MJCF body, where it stands (a task object's nominal ``x, y, yaw``; a fixture's
default ``x, y``), its footprint and resting height for scene sampling, its place in the goal
scene, the geoms whose colour domain randomization jitters, the point a hand must reach, and
the rows it adds to the env's privileged ``object_poses`` (and so to the state prior's
features, :mod:`assistron.policies.state.features`). The scene (``scene.build_mjcf``), the env,
scene sampling (``randomization``), the expert's grasp clearance and the state prior read this
registry; none keeps its own list. Adding an object is one :func:`register_object` call here,
plus its sub-task (``docs/architecture.md``, "Where to change what"; ``tests/sim/test_objects.py``
adds a toy one with its sub-task). Registered at import, as the table's are, it is counted
everywhere, the state prior included; one registered later (a test, a plugin) reaches the scene,
the env and the sampling built after it, not the state prior's import-time counts.

Order. Everything that walks the registry does so by kind, each kind in registration order:
the MJCF holds the fixtures, then the task objects, then the distractors; ``object_poses`` rows
are the task objects' (one each), then the fixtures' (the cabinet's drawer handle).

This module imports nothing else of :mod:`assistron.sim`: the scene imports it. A body builder
receives the :class:`~assistron.sim.scene.SceneConfig` (typed :data:`SceneConfigLike` here).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from assistron.errors import ConfigError
from assistron.util.registry import Registry

SceneConfigLike = Any
"""An :class:`assistron.sim.scene.SceneConfig` (not imported: the scene imports this module)."""
Pose = tuple[np.ndarray, np.ndarray]
"""Position (3) and unit quaternion ``w x y z`` (4), world frame."""
PoseReader = Callable[[Any, Any], Pose]
"""``(model, data) -> Pose``: one row of the env's ``object_poses``."""
GoalPose = Callable[[SceneConfigLike, Mapping[str, tuple[float, float]], float], Pose]
"""``(scene config, fixture xy, drawer opening) -> Pose`` in the paper's goal scene."""

FIXTURE, OBJECT, DISTRACTOR = "fixture", "object", "distractor"
KINDS: tuple[str, ...] = (FIXTURE, OBJECT, DISTRACTOR)
"""``fixture``: welded (its xy moves through ``model.body_pos``); ``object``: a free-joint task
object, at its nominal pose plus noise, may be left out; ``distractor``: a free body parked off
the table unless domain randomization puts it on."""

# Drawer cabinet geometry (cabinet frame = centre of its footprint, on the table).
CAB_DEPTH, CAB_WIDTH, CAB_HEIGHT, CAB_WALL = 0.30, 0.28, 0.13, 0.01
DRAWER_DEPTH, DRAWER_WIDTH, DRAWER_HEIGHT, DRAWER_WALL = 0.28, 0.24, 0.085, 0.008
# Vertical bar pull on the drawer front (grasped from above, fingers on either side).
HANDLE_STANDOFF, HANDLE_RADIUS, HANDLE_HALF_LEN, HANDLE_Z = 0.05, 0.008, 0.032, 0.068
DRAWER_JOINT = "drawer_slide"


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about world z."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def body_pose(name: str) -> PoseReader:
    """The world pose of body ``name`` (views into ``data``)."""

    def read(model: Any, data: Any) -> Pose:
        bid = model.body(name).id
        return data.xpos[bid], data.xquat[bid]

    return read


def body_point(name: str) -> Callable[[Any, Any], np.ndarray]:
    """The world position of body ``name`` (a copy)."""

    def point(model: Any, data: Any) -> np.ndarray:
        return data.xpos[model.body(name).id].copy()

    return point


@dataclass(frozen=True)
class SceneObject:
    """One thing on the table.

    ``body(scene_config)``: its MJCF ``<body name=name>`` (a fixture's at :func:`fixture_xy`; a
    free body with a ``<freejoint name="{name}_free"/>``). ``footprint``: radius (m) kept clear
    by scene sampling and by the expert's fingertips. ``home``: a task object's nominal
    ``(x, y, yaw)``, a fixture's default ``(x, y, _)``. ``rest_height``: the centre's height
    lying on the table (m, or a function of the scene config). ``goal``: its pose in the goal
    scene (None: parked off the table). ``color_geoms``: geoms whose colour domain
    randomization jitters (None: the geom named like the body for free bodies, none for a
    fixture). ``state_rows``: ``(row name, pose reader)`` pairs it adds to ``object_poses``
    (None: its own pose for a task object, none otherwise). ``reach``: where a hand must get to
    (None: its body's position). ``parts``: other bodies it holds (the cabinet's ``drawer``),
    which a sub-task may name as its object.
    """

    name: str
    kind: str
    body: Callable[[SceneConfigLike], str]
    footprint: float
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rest_height: float | Callable[[SceneConfigLike], float] = 0.0
    goal: GoalPose | None = None
    color_geoms: tuple[str, ...] | None = None
    state_rows: tuple[tuple[str, PoseReader], ...] | None = None
    reach: Callable[[Any, Any], np.ndarray] | None = None
    parts: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.name or not callable(self.body):
            raise ConfigError("a SceneObject needs a name and a body(scene_config) -> MJCF")
        if self.kind not in KINDS:
            raise ConfigError(
                f"object {self.name!r}: kind must be one of {KINDS}, not {self.kind!r}"
            )
        if not self.footprint > 0:
            raise ConfigError(
                f"object {self.name!r}: footprint (m) must be > 0, not {self.footprint}"
            )
        if len(self.home) != 3:
            raise ConfigError(f"object {self.name!r}: home is (x, y, yaw); got {self.home}")
        free = self.kind != FIXTURE
        defaults = {
            "color_geoms": (self.name,) if free else (),
            "state_rows": ((self.name, body_pose(self.name)),) if self.kind == OBJECT else (),
            "reach": body_point(self.name),
        }
        for key, value in defaults.items():
            if getattr(self, key) is None:
                object.__setattr__(self, key, value)

    def resting_height(self, sc: SceneConfigLike) -> float:
        """Height (m) of its centre when it lies on the table."""
        h = self.rest_height
        return float(h(sc)) if callable(h) else float(h)

    def reach_point(self, model: Any, data: Any) -> np.ndarray:
        """Where a hand must get to (the evaluator's approach-failure distance)."""
        return (self.reach or body_point(self.name))(model, data)


OBJECTS: Registry[SceneObject] = Registry("object")
"""Every object of the scene by name, in registration order."""


def register_object(obj: SceneObject) -> SceneObject:
    """Add ``obj``; a clashing name (or ``object_poses`` row name) raises ConfigError."""
    if obj.name in OBJECTS and OBJECTS.get(obj.name) is obj:
        return obj
    if obj.name in OBJECTS:
        raise ConfigError(f"an object named {obj.name!r} is already registered")
    taken = state_row_names()
    clash = [row for row, _ in obj.state_rows or () if row in taken]
    if clash:
        raise ConfigError(f"object {obj.name!r}: object_poses rows {clash} are already taken")
    return OBJECTS.add(obj.name, obj, obj.kind)


def unregister_object(name: str) -> None:
    """Remove a registered object (tests and plugins; ``subtasks.registered(subtask, *objects)``
    registers a sub-task with its new objects for a ``with`` block)."""
    OBJECTS.remove(name)


def get_object(name: str) -> SceneObject:
    """The object ``name``; an unknown name raises ConfigError listing the known ones."""
    return OBJECTS.get(name)


def of_kind(*kinds: str) -> tuple[SceneObject, ...]:
    """The registered objects of ``kinds`` (every kind when none), grouped in that order, each
    group in registration order."""
    return tuple(o for kind in kinds or KINDS for _, o in OBJECTS.items() if o.kind == kind)


def object_names(*kinds: str) -> tuple[str, ...]:
    """Names of :func:`of_kind` ``kinds``."""
    return tuple(o.name for o in of_kind(*kinds))


def owner(body: str) -> SceneObject:
    """The object named ``body`` or holding it as a part (the cabinet holds the drawer)."""
    for _, o in OBJECTS.items():
        if body == o.name or body in o.parts:
            return o
    raise ConfigError(
        f"no registered object is or holds a body {body!r}; register its SceneObject "
        f"(assistron.sim.objects.register_object) first; known: {', '.join(OBJECTS.names())}"
    )


def state_rows() -> tuple[tuple[str, PoseReader], ...]:
    """The rows of the env's ``object_poses``: task objects' first, then fixtures'."""
    return tuple(row for o in of_kind(OBJECT, FIXTURE, DISTRACTOR) for row in o.state_rows or ())


def state_row_names() -> tuple[str, ...]:
    """Names of :func:`state_rows` (the table's: grape, avocado, marker, toothpaste,
    drawer_handle)."""
    return tuple(name for name, _ in state_rows())


def default_fixture_xy() -> dict[str, tuple[float, float]]:
    """Each registered fixture's default ``(x, y)``: ``SceneConfig.fixture_pos``'s default."""
    return {o.name: (o.home[0], o.home[1]) for o in of_kind(FIXTURE)}


def fixture_xy(sc: SceneConfigLike, name: str) -> tuple[float, float]:
    """Where fixture ``name`` stands: ``sc.fixture_pos``, else its registered default."""
    xy = sc.fixture_pos.get(name)
    return xy if xy is not None else (get_object(name).home[0], get_object(name).home[1])


# --------------------------------------------------------------------------------- fixtures
def _cup(name: str, rgba: str, cfg: SceneConfigLike) -> str:
    """Hollow cup from a disc bottom and ``cup_segments`` wall boxes."""
    r, h, w, n = cfg.cup_inner_radius, cfg.cup_height, cfg.cup_wall, cfg.cup_segments
    x, y = fixture_xy(cfg, name)
    seg_half = (r + w) * math.tan(math.pi / n) + 0.002
    geoms = [
        f'<geom name="{name}_bottom" type="cylinder" size="{r + w:.4f} 0.004" pos="0 0 0.004" '
        f'rgba="{rgba}" class="fixture"/>'
    ]
    for k in range(n):
        a = 2 * math.pi * k / n
        cx, cy = (r + w / 2) * math.cos(a), (r + w / 2) * math.sin(a)
        geoms.append(
            f'<geom name="{name}_wall{k}" type="box" size="{w / 2:.4f} {seg_half:.4f} {h / 2:.4f}" '
            f'pos="{cx:.4f} {cy:.4f} {h / 2:.4f}" euler="0 0 {a:.4f}" rgba="{rgba}" '
            'class="fixture"/>'
        )
    return f'<body name="{name}" pos="{x} {y} 0">\n' + "\n".join(geoms) + "\n</body>"


def _box(cfg: SceneConfigLike) -> str:
    """Open cardboard box: bottom and four walls."""
    x, y = fixture_xy(cfg, "box")
    a, h, w = cfg.box_inner_half, cfg.box_height, 0.006
    rgba = "0.72 0.55 0.36 1"
    o = a + w / 2
    geoms = [
        f'<geom name="box_bottom" type="box" size="{a + w:.4f} {a + w:.4f} 0.003" pos="0 0 0.003" '
        f'rgba="{rgba}" class="fixture"/>',
        f'<geom name="box_wall_px" type="box" size="{w / 2} {a + w:.4f} {h / 2}" '
        f'pos="{o:.4f} 0 {h / 2}" rgba="{rgba}" class="fixture"/>',
        f'<geom name="box_wall_nx" type="box" size="{w / 2} {a + w:.4f} {h / 2}" '
        f'pos="{-o:.4f} 0 {h / 2}" rgba="{rgba}" class="fixture"/>',
        f'<geom name="box_wall_py" type="box" size="{a:.4f} {w / 2} {h / 2}" '
        f'pos="0 {o:.4f} {h / 2}" rgba="{rgba}" class="fixture"/>',
        f'<geom name="box_wall_ny" type="box" size="{a:.4f} {w / 2} {h / 2}" '
        f'pos="0 {-o:.4f} {h / 2}" rgba="{rgba}" class="fixture"/>',
    ]
    return f'<body name="box" pos="{x} {y} 0">\n' + "\n".join(geoms) + "\n</body>"


def _cabinet(cfg: SceneConfigLike) -> str:
    """Drawer cabinet; the drawer slides toward the robot (-x) on ``drawer_slide``."""
    x, y = fixture_xy(cfg, "cabinet")
    d, wd, h, t = CAB_DEPTH / 2, CAB_WIDTH / 2, CAB_HEIGHT, CAB_WALL
    wood = "0.55 0.38 0.24 1"
    cab = [
        f'<geom name="cab_top" type="box" size="{d} {wd} {t / 2}" pos="0 0 {h - t / 2}" '
        f'rgba="{wood}" class="fixture"/>',
        f'<geom name="cab_left" type="box" size="{d} {t / 2} {h / 2}" pos="0 {wd - t / 2} {h / 2}" '
        f'rgba="{wood}" class="fixture"/>',
        f'<geom name="cab_right" type="box" size="{d} {t / 2} {h / 2}" '
        f'pos="0 {-wd + t / 2} {h / 2}" rgba="{wood}" class="fixture"/>',
        f'<geom name="cab_back" type="box" size="{t / 2} {wd} {h / 2}" pos="{d - t / 2} 0 {h / 2}" '
        f'rgba="{wood}" class="fixture"/>',
        f'<geom name="cab_floor" type="box" size="{d} {wd} 0.003" pos="0 0 0.003" '
        f'rgba="{wood}" class="fixture"/>',
    ]
    return (
        f'<body name="cabinet" pos="{x} {y} 0">\n'
        + "\n".join(cab)
        + "\n"
        + _drawer(cfg, wood)
        + "\n</body>"
    )


def _drawer(cfg: SceneConfigLike, wood: str) -> str:
    """The drawer on its slide, with the handle bar (body frame: its front face plane at x=0,
    the cabinet frame's x = -CAB_DEPTH / 2 when closed)."""
    wd, h, t = CAB_WIDTH / 2, CAB_HEIGHT, CAB_WALL
    front = "0.82 0.80 0.74 1"
    dd, dw, dh, dt = DRAWER_DEPTH / 2, DRAWER_WIDTH / 2, DRAWER_HEIGHT, DRAWER_WALL
    dz = 0.012  # drawer bottom height above the table
    fx = -CAB_DEPTH / 2  # drawer front face plane when closed (cabinet frame)
    hx = fx - HANDLE_STANDOFF
    dr = [
        f'<geom name="drawer_front" type="box" size="{dt / 2} {wd - t - 0.002:.4f} '
        f'{(h - t - dz) / 2 - 0.002:.4f}" pos="{dt / 2} 0 {dz + (h - t - dz) / 2:.4f}" '
        f'rgba="{front}" class="fixture"/>',
        f'<geom name="drawer_bottom" type="box" size="{dd} {dw} 0.003" pos="{dd} 0 {dz + 0.003}" '
        f'rgba="{wood}" class="fixture"/>',
        f'<geom name="drawer_back" type="box" size="{dt / 2} {dw} {dh / 2}" '
        f'pos="{2 * dd - dt / 2} 0 {dz + dh / 2}" rgba="{wood}" class="fixture"/>',
        f'<geom name="drawer_left" type="box" size="{dd} {dt / 2} {dh / 2}" '
        f'pos="{dd} {dw - dt / 2} {dz + dh / 2}" rgba="{wood}" class="fixture"/>',
        f'<geom name="drawer_right" type="box" size="{dd} {dt / 2} {dh / 2}" '
        f'pos="{dd} {-dw + dt / 2} {dz + dh / 2}" rgba="{wood}" class="fixture"/>',
        f'<geom name="handle_bar" type="capsule" size="{HANDLE_RADIUS}" '
        f'fromto="{hx - fx} 0 {HANDLE_Z - HANDLE_HALF_LEN} '
        f'{hx - fx} 0 {HANDLE_Z + HANDLE_HALF_LEN}" '
        'rgba="0.25 0.25 0.28 1" class="fixture"/>',
        f'<geom name="handle_post_top" type="box" size="{HANDLE_STANDOFF / 2} 0.005 0.005" '
        f'pos="{(hx - fx) / 2} 0 {HANDLE_Z + HANDLE_HALF_LEN - 0.006}" rgba="0.25 0.25 0.28 1" '
        'class="fixture"/>',
        f'<geom name="handle_post_bottom" type="box" size="{HANDLE_STANDOFF / 2} 0.005 0.005" '
        f'pos="{(hx - fx) / 2} 0 {HANDLE_Z - HANDLE_HALF_LEN + 0.006}" rgba="0.25 0.25 0.28 1" '
        'class="fixture"/>',
        f'<site name="drawer_interior" type="box" pos="{dd} 0 {dz + dh / 2}" '
        f'size="{dd - dt} {dw - dt} {dh / 2}" rgba="0 1 0 0" group="4"/>',
        f'<site name="handle" pos="{hx - fx} 0 {HANDLE_Z}" size="0.005" rgba="0 0 1 0" group="4"/>',
    ]
    return (
        f'<body name="drawer" pos="{fx} 0 0">\n'
        f'<joint name="{DRAWER_JOINT}" type="slide" axis="-1 0 0" range="0 {cfg.drawer_travel}" '
        'damping="4" frictionloss="0.3" armature="0.05" limited="true"/>\n'
        '<inertial pos="0.14 0 0.04" mass="0.6" diaginertia="0.005 0.005 0.005"/>\n'
        + "\n".join(dr)
        + "\n</body>"
    )


def _handle_point(model: Any, data: Any) -> np.ndarray:
    return data.site_xpos[model.site("handle").id].copy()


def _handle_pose(model: Any, data: Any) -> Pose:
    """The drawer handle's position with the drawer's orientation."""
    return data.site_xpos[model.site("handle").id], data.xquat[model.body("drawer").id]


# ---------------------------------------------------------------------------- task objects
def free_body(name: str, pos: str, geoms: str) -> str:
    """A free body's MJCF: ``geoms`` in a body with the free joint ``{name}_free`` the env
    places it by (at ``pos`` until then)."""
    return f'<body name="{name}" pos="{pos}"><freejoint name="{name}_free"/>{geoms}</body>'


def _grape(cfg: SceneConfigLike) -> str:
    r = cfg.grape_radius
    return free_body(
        "grape",
        f"0.4 0.1 {r}",
        (
            f'<geom name="grape" type="sphere" size="{r}" mass="0.007" rgba="0.42 0.12 0.45 1" '
            'class="object" condim="6" friction="1.0 0.01 0.002"/>'
        ),
    )


def _avocado(cfg: SceneConfigLike) -> str:
    ax, ay, az = cfg.avocado_half
    return free_body(
        "avocado",
        f"0.4 -0.2 {az}",
        (
            f'<geom name="avocado" type="ellipsoid" size="{ax} {ay} {az}" mass="0.17" '
            'rgba="0.18 0.30 0.10 1" class="object"/>'
        ),
    )


def _cap(obj: str, size: str, y: float, mass: str, rgba: str, contact: str) -> str:
    """A cylinder cap on a long object's end, ``y`` along its body y axis (its length)."""
    return (
        f'<geom name="{obj}_cap" type="cylinder" size="{size}" pos="0 {y} 0" euler="1.5708 0 0" '
        f'mass="{mass}" rgba="{rgba}" {contact}/>'
    )


def _marker(cfg: SceneConfigLike) -> str:
    r, half = cfg.marker_radius, cfg.marker_half_length
    body = (
        f'<geom name="marker" type="capsule" size="{r} {half}" euler="1.5708 0 0" mass="0.015" '
        'rgba="0.05 0.05 0.05 1" class="object"/>'
    )
    cap = _cap(
        "marker",
        f"{r + 0.0005} 0.02",
        half - 0.01,
        "0.002",
        "0.85 0.85 0.85 1",
        'contype="0" conaffinity="0"',
    )
    return free_body("marker", f"0.45 0.0 {r}", body + cap)


def _toothpaste(cfg: SceneConfigLike) -> str:
    tx, ty, tz = cfg.toothpaste_half
    body = (
        f'<geom name="toothpaste" type="box" size="{ty} {tx} {tz}" mass="0.10" '
        'rgba="0.92 0.92 0.95 1" class="object"/>'
    )
    cap = _cap("toothpaste", "0.011 0.01", tx + 0.009, "0.003", "0.85 0.1 0.1 1", 'class="object"')
    return free_body("toothpaste", f"0.36 0.0 {tz}", body + cap)


_UPRIGHT = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])  # body y -> z


def _grape_goal(sc: SceneConfigLike, fixtures: Mapping[str, tuple[float, float]], opening: float):
    """In the open drawer, near its front."""
    cx, cy = fixtures["cabinet"]
    front_x = cx - CAB_DEPTH / 2 - opening  # drawer front face when open
    grape = np.array([front_x + DRAWER_WALL + 0.05, cy, 0.019 + sc.grape_radius + 0.001])
    return grape, np.array([1.0, 0, 0, 0])


def _avocado_goal(sc: SceneConfigLike, fixtures: Mapping[str, tuple[float, float]], _: float):
    """In the box."""
    bx, by = fixtures["box"]
    return np.array([bx, by, 0.006 + sc.avocado_half[2] + 0.002]), yaw_quat(0.4)


def _upright_in(cup: str, z: Callable[[SceneConfigLike], float]) -> GoalPose:
    """Standing upright in ``cup``, its centre at height ``z(scene config)``."""

    def goal(sc: SceneConfigLike, fixtures: Mapping[str, tuple[float, float]], _: float) -> Pose:
        x, y = fixtures[cup]
        return np.array([x, y, z(sc)]), _UPRIGHT

    return goal


# ----------------------------------------------------------------------------- distractors
def _distractor_body(k: int, shape: str, size: str, cfg: SceneConfigLike) -> str:
    return free_body(
        f"distractor{k}",
        f"{-2.0 - 0.15 * k} 2.6 -0.70",
        (
            f'<geom name="distractor{k}" type="{shape}" size="{size}" mass="0.08" '
            'rgba="0.8 0.6 0.2 1" class="object"/>'
        ),
    )


def _distractor(k: int, shape: str, size: str, height: float) -> SceneObject:
    body = functools.partial(_distractor_body, k, shape, size)
    return SceneObject(f"distractor{k}", DISTRACTOR, body, 0.04, rest_height=height)


def _cup_fixture(name: str, rgba: str, xy: tuple[float, float]) -> SceneObject:
    return SceneObject(name, FIXTURE, functools.partial(_cup, name, rgba), 0.06, (*xy, 0.0))


# ------------------------------------------------------------------ the paper's table (Fig. 4)
register_object(
    SceneObject(
        "cabinet",
        FIXTURE,
        _cabinet,
        0.21,
        (0.67, 0.33, 0.0),
        parts=("drawer",),
        reach=_handle_point,
        state_rows=(("drawer_handle", _handle_pose),),
    )
)
register_object(
    SceneObject("box", FIXTURE, _box, 0.13, (0.60, -0.33, 0.0), color_geoms=("box_bottom",))
)
register_object(_cup_fixture("red_cup", "0.80 0.10 0.10 1", (0.76, 0.08)))
register_object(_cup_fixture("blue_cup", "0.12 0.25 0.80 1", (0.76, -0.10)))
register_object(
    SceneObject(
        "grape",
        OBJECT,
        _grape,
        0.02,
        (0.47, 0.12, 0.0),
        rest_height=lambda sc: sc.grape_radius,
        goal=_grape_goal,
    )
)
register_object(
    SceneObject(
        "avocado",
        OBJECT,
        _avocado,
        0.05,
        (0.41, -0.17, 0.3),
        rest_height=lambda sc: sc.avocado_half[2],
        goal=_avocado_goal,
    )
)
register_object(
    SceneObject(  # yaw 0: along world y (the marker's body y is its length)
        "marker",
        OBJECT,
        _marker,
        0.07,
        (0.55, -0.02, 0.0),
        rest_height=lambda sc: sc.marker_radius,
        goal=_upright_in(
            "red_cup", lambda sc: 0.008 + sc.marker_half_length + sc.marker_radius + 0.002
        ),
    )
)
register_object(
    SceneObject(  # yaw 0: along world y, as the marker
        "toothpaste",
        OBJECT,
        _toothpaste,
        0.08,
        (0.35, -0.01, 0.0),
        rest_height=lambda sc: sc.toothpaste_half[2],
        goal=_upright_in("blue_cup", lambda sc: 0.008 + sc.toothpaste_half[0] + 0.002),
    )
)
register_object(_distractor(0, "box", "0.025 0.025 0.025", 0.025))
register_object(_distractor(1, "cylinder", "0.025 0.04", 0.04))
register_object(_distractor(2, "sphere", "0.03", 0.03))
