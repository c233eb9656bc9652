"""Seeded initial scenes, the paper's goal scene, and domain-randomization knobs.

The default (no domain randomization) is the paper's initial table (Fig. "exp setup" (a)) with a
small seeded position/yaw noise; :func:`goal_layout` is the goal scene (b): drawer open, grape in
the drawer, avocado in the box, marker in the red cup, toothpaste in the blue cup. What is on the
table, each thing's nominal pose, footprint, resting height and goal pose come from the object
registry (:mod:`assistron.sim.objects`); the draws walk it fixtures first, then task objects,
then distractors, each in registration order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from assistron.sim import objects, scene
from assistron.sim.objects import yaw_quat

#: Region (x range, y range) where objects may be put under domain randomization.
DR_TABLE_REGION: tuple[tuple[float, float], tuple[float, float]] = ((0.32, 0.62), (-0.22, 0.22))


@dataclass
class RandomizationConfig:
    """Knobs for initial-scene sampling. Defaults = paper layout + small seeded noise."""

    position_noise: float = 0.015  # uniform +- metres on each object's nominal xy
    yaw_noise: float = 0.2  # uniform +- rad on each object's nominal yaw
    fixture_noise: float = 0.0  # uniform +- metres on receptacle positions
    shuffle_objects: bool = False  # sample object xy anywhere in DR_TABLE_REGION
    object_keep_prob: float = 1.0  # each object present with this probability (others parked)
    max_distractors: int = 0  # 0..3 distractor objects put on the table
    light_jitter: float = 0.0  # relative jitter of light intensity / direction
    color_jitter: float = 0.0  # additive jitter on object / fixture colours (0..1 scale)
    camera_jitter: float = 0.0  # metres of exterior-camera position jitter (and 10x in mrad)
    initial_drawer_open: tuple[float, float] = (0.0, 0.0)  # uniform opening range (m)
    arm_noise: float = 0.02  # uniform +- rad on the home joint configuration
    resample_overlaps: bool = False  # redraw noisy nominal positions that overlap (shuffle does)

    @classmethod
    def broad(cls) -> RandomizationConfig:
        """Around the paper's table: wider layout noise, object subsets, distractors, lighting,
        colours, camera jitter and a varied start pose, objects near their usual places."""
        return cls(
            position_noise=0.05,
            yaw_noise=0.8,
            fixture_noise=0.02,
            object_keep_prob=0.9,
            camera_jitter=0.02,
            initial_drawer_open=(0.0, 0.03),
            resample_overlaps=True,
            **_VARIED_LOOK,
        )

    @classmethod
    def domain_randomized(cls) -> RandomizationConfig:
        """A wide preset for training generalist policies on many scenes (objects anywhere in
        :data:`DR_TABLE_REGION`)."""
        return cls(
            position_noise=0.03,
            yaw_noise=math.pi,
            fixture_noise=0.04,
            shuffle_objects=True,
            object_keep_prob=0.85,
            camera_jitter=0.03,
            initial_drawer_open=(0.0, 0.05),
            **_VARIED_LOOK,
        )


_VARIED_LOOK: dict[str, float] = {
    "max_distractors": 3,
    "light_jitter": 0.3,
    "color_jitter": 0.15,
    "arm_noise": 0.1,
}
"""What both wide presets vary alike: distractors, lighting, colours and the start pose."""


@dataclass
class Layout:
    """One concrete scene: object poses, fixture positions and appearance."""

    object_poses: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (pos(3), quat wxyz(4))
    fixture_xy: dict[str, tuple[float, float]]
    drawer_opening: float = 0.0
    arm_qpos: np.ndarray = field(default_factory=lambda: scene.HOME_QPOS.copy())
    gripper: float = 0.0
    rgba_offsets: dict[str, np.ndarray] = field(default_factory=dict)  # geom name -> rgba delta
    light_scale: float = 1.0
    light_dir_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    camera_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    present: tuple[str, ...] = field(default_factory=lambda: objects.object_names(objects.OBJECT))


def parked_pose(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Off-table parking spot (on the floor) for absent objects and unused distractors."""
    k = objects.object_names(objects.OBJECT, objects.DISTRACTOR).index(name)
    return np.array([-2.5 - 0.15 * k, 2.6, -0.70]), np.array([1.0, 0.0, 0.0, 0.0])


Placed = list[tuple[np.ndarray, float]]
"""Footprints already on the table: (xy, radius)."""
Rng = np.random.Generator
Box = tuple[float, float, float, float]
"""A table area (x0, x1, y0, y1)."""


def _free(xy: np.ndarray, r: float, placed: Placed, keep_out: Box | None = None) -> bool:
    """No overlap with placed footprints nor with the ``keep_out`` box (x0, x1, y0, y1)."""
    if keep_out is not None:
        x0, x1, y0, y1 = keep_out
        dx = max(x0 - xy[0], 0.0, xy[0] - x1)
        dy = max(y0 - xy[1], 0.0, xy[1] - y1)
        if math.hypot(dx, dy) < r:
            return False
    return all(np.linalg.norm(xy - p) > r + q for p, q in placed)


def drawer_sweep(
    cabinet_xy: tuple[float, float], travel: float
) -> tuple[float, float, float, float]:
    """Table area (x0, x1, y0, y1) swept by the drawer when it is pulled out (kept clear)."""
    cx, cy = cabinet_xy
    front = cx - objects.CAB_DEPTH / 2
    half = objects.CAB_WIDTH / 2 + 0.01
    return front - travel - objects.HANDLE_STANDOFF - 0.02, front, cy - half, cy + half


def _on_table(
    obj: objects.SceneObject, xy: np.ndarray, yaw: float, sc: scene.SceneConfig
) -> objects.Pose:
    """Lying on the table at ``xy`` (1 mm above it), turned by ``yaw``."""
    return np.array([xy[0], xy[1], obj.resting_height(sc) + 0.001]), yaw_quat(yaw)


def _fixtures(
    rng: Rng, cfg: RandomizationConfig, sc: scene.SceneConfig, placed: Placed
) -> dict[str, tuple[float, float]]:
    """Each fixture at its position plus ``fixture_noise``."""
    fixture_xy: dict[str, tuple[float, float]] = {}
    for obj in objects.of_kind(objects.FIXTURE):
        base = np.array(objects.fixture_xy(sc, obj.name), float)
        xy = base + rng.uniform(-cfg.fixture_noise, cfg.fixture_noise, 2)
        fixture_xy[obj.name] = (float(xy[0]), float(xy[1]))
        placed.append((xy, obj.footprint))
    return fixture_xy


def _task_objects(
    rng: Rng, cfg: RandomizationConfig, sc: scene.SceneConfig, placed: Placed, sweep: Box
) -> tuple[dict[str, objects.Pose], tuple[str, ...]]:
    """Each task object kept with ``object_keep_prob``, near its nominal pose (or anywhere in
    :data:`DR_TABLE_REGION` when shuffled), clear of the drawer's sweep; the rest parked."""
    poses: dict[str, objects.Pose] = {}
    present = []
    for obj in objects.of_kind(objects.OBJECT):
        keep = cfg.object_keep_prob >= 1.0 or rng.uniform() < cfg.object_keep_prob
        if not keep:
            poses[obj.name] = parked_pose(obj.name)
            continue
        x0, y0, yaw0 = obj.home
        for _ in range(200):
            if cfg.shuffle_objects:
                (xa, xb), (ya, yb) = DR_TABLE_REGION
                xy = np.array([rng.uniform(xa, xb), rng.uniform(ya, yb)])
            else:
                xy = np.array([x0, y0]) + rng.uniform(-cfg.position_noise, cfg.position_noise, 2)
            retry = cfg.shuffle_objects or cfg.resample_overlaps
            if _free(xy, obj.footprint, placed, sweep) or not retry:
                break
        placed.append((xy, obj.footprint))
        poses[obj.name] = _on_table(obj, xy, yaw0 + rng.uniform(-cfg.yaw_noise, cfg.yaw_noise), sc)
        present.append(obj.name)
    return poses, tuple(present)


def _distractors(
    rng: Rng, cfg: RandomizationConfig, sc: scene.SceneConfig, placed: Placed, sweep: Box
) -> dict[str, objects.Pose]:
    """Up to ``max_distractors`` distractors anywhere around the table's middle; the rest
    parked."""
    poses: dict[str, objects.Pose] = {}
    n_dis = int(rng.integers(0, cfg.max_distractors + 1)) if cfg.max_distractors > 0 else 0
    for k, obj in enumerate(objects.of_kind(objects.DISTRACTOR)):
        if k >= n_dis:
            poses[obj.name] = parked_pose(obj.name)
            continue
        (xa, xb), (ya, yb) = DR_TABLE_REGION
        for _ in range(200):
            xy = np.array([rng.uniform(xa, xb + 0.1), rng.uniform(ya - 0.1, yb + 0.1)])
            if _free(xy, obj.footprint, placed, sweep):
                break
        placed.append((xy, obj.footprint))
        poses[obj.name] = _on_table(obj, xy, rng.uniform(-math.pi, math.pi), sc)
    return poses


def _colors(rng: Rng, cfg: RandomizationConfig) -> dict[str, np.ndarray]:
    """An rgb offset for the free bodies' colour geoms, the table top, then the fixtures'."""
    if cfg.color_jitter <= 0:
        return {}
    free = [
        g for o in objects.of_kind(objects.OBJECT, objects.DISTRACTOR) for g in o.color_geoms or ()
    ]
    fixed = [g for o in objects.of_kind(objects.FIXTURE) for g in o.color_geoms or ()]
    rgba: dict[str, np.ndarray] = {}
    for geom in (*free, "table", *fixed):
        delta = rng.uniform(-cfg.color_jitter, cfg.color_jitter, 4)
        delta[3] = 0.0
        rgba[geom] = delta
    return rgba


def sample_layout(
    seed: int | None, cfg: RandomizationConfig | None = None, sc: scene.SceneConfig | None = None
) -> Layout:
    """Draw an initial scene; deterministic for a given ``seed`` and configuration."""
    cfg = cfg or RandomizationConfig()
    sc = sc or scene.SceneConfig()
    rng = np.random.default_rng(seed)
    placed: Placed = []
    fixture_xy = _fixtures(rng, cfg, sc, placed)
    sweep = drawer_sweep(fixture_xy["cabinet"], sc.drawer_travel)
    poses, present = _task_objects(rng, cfg, sc, placed, sweep)
    poses.update(_distractors(rng, cfg, sc, placed, sweep))
    return Layout(  # the rest drawn in this order
        object_poses=poses,
        fixture_xy=fixture_xy,
        rgba_offsets=_colors(rng, cfg),
        drawer_opening=float(rng.uniform(*cfg.initial_drawer_open)),
        arm_qpos=scene.HOME_QPOS + rng.uniform(-cfg.arm_noise, cfg.arm_noise, 7),
        light_scale=float(1.0 + rng.uniform(-cfg.light_jitter, cfg.light_jitter)),
        light_dir_offset=rng.uniform(-cfg.light_jitter, cfg.light_jitter, 3),
        camera_offset=rng.uniform(-cfg.camera_jitter, cfg.camera_jitter, 3),
        present=present,
    )


def goal_layout(sc: scene.SceneConfig | None = None, drawer_opening: float = 0.16) -> Layout:
    """The paper's goal scene (Fig. "exp setup" (b)), objects placed by hand: each task object
    at its registered goal pose (parked if it has none), the distractors parked."""
    sc = sc or scene.SceneConfig()
    fixture_xy = {
        obj.name: objects.fixture_xy(sc, obj.name) for obj in objects.of_kind(objects.FIXTURE)
    }
    poses = {
        obj.name: obj.goal(sc, fixture_xy, drawer_opening) if obj.goal else parked_pose(obj.name)
        for obj in objects.of_kind(objects.OBJECT, objects.DISTRACTOR)
    }
    return Layout(object_poses=poses, fixture_xy=fixture_xy, drawer_opening=drawer_opening)
