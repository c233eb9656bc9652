"""Seeded initial scenes, the paper's goal scene, and domain-randomization knobs.

The default (no domain randomization) is the paper's initial table (Fig. "exp setup" (a)) with a
small seeded position/yaw noise; :func:`goal_layout` is the goal scene (b): drawer open, grape in
the drawer, avocado in the box, marker in the red cup, toothpaste in the blue cup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from assistron.sim import scene as S

#: Nominal initial (x, y, yaw) of each object on the table. Yaw 0: the marker and the
#: toothpaste lie along the world y axis (their body y axis is their long axis).
DEFAULT_OBJECT_XY_YAW: dict[str, tuple[float, float, float]] = {
    "grape": (0.47, 0.12, 0.0),
    "avocado": (0.41, -0.17, 0.3),
    "marker": (0.55, -0.02, 0.0),
    "toothpaste": (0.35, -0.01, 0.0),
}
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
            shuffle_objects=False,
            object_keep_prob=0.9,
            max_distractors=3,
            light_jitter=0.3,
            color_jitter=0.15,
            camera_jitter=0.02,
            initial_drawer_open=(0.0, 0.03),
            arm_noise=0.1,
            resample_overlaps=True,
        )

    @classmethod
    def domain_randomized(cls) -> RandomizationConfig:
        """A wide preset for training generalist policies on many scenes."""
        return cls(
            position_noise=0.03,
            yaw_noise=math.pi,
            fixture_noise=0.04,
            shuffle_objects=True,
            object_keep_prob=0.85,
            max_distractors=3,
            light_jitter=0.3,
            color_jitter=0.15,
            camera_jitter=0.03,
            initial_drawer_open=(0.0, 0.05),
            arm_noise=0.1,
        )


@dataclass
class Layout:
    """One concrete scene: object poses, fixture positions and appearance."""

    object_poses: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (pos(3), quat wxyz(4))
    fixture_xy: dict[str, tuple[float, float]]
    drawer_opening: float = 0.0
    arm_qpos: np.ndarray = field(default_factory=lambda: S.HOME_QPOS.copy())
    gripper: float = 0.0
    rgba_offsets: dict[str, np.ndarray] = field(default_factory=dict)  # geom name -> rgba delta
    light_scale: float = 1.0
    light_dir_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    camera_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    present: tuple[str, ...] = S.OBJECT_NAMES


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about world z."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def resting_height(name: str, sc: S.SceneConfig) -> float:
    """Height of an object's centre when it lies on the table."""
    return {
        "grape": sc.grape_radius,
        "avocado": sc.avocado_half[2],
        "marker": sc.marker_radius,
        "toothpaste": sc.toothpaste_half[2],
        "distractor0": 0.025,
        "distractor1": 0.04,
        "distractor2": 0.03,
    }[name]


def parked_pose(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Off-table parking spot (on the floor) for absent objects and unused distractors."""
    names = S.OBJECT_NAMES + S.DISTRACTOR_NAMES
    k = names.index(name)
    return np.array([-2.5 - 0.15 * k, 2.6, -0.70]), np.array([1.0, 0.0, 0.0, 0.0])


def _free(
    xy: np.ndarray,
    r: float,
    placed: list[tuple[np.ndarray, float]],
    keep_out: tuple[float, float, float, float] | None = None,
) -> bool:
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
    front = cx - S.CAB_DEPTH / 2
    half = S.CAB_WIDTH / 2 + 0.01
    return front - travel - S.HANDLE_STANDOFF - 0.02, front, cy - half, cy + half


def sample_layout(
    seed: int | None, cfg: RandomizationConfig | None = None, sc: S.SceneConfig | None = None
) -> Layout:
    """Draw an initial scene; deterministic for a given ``seed`` and configuration."""
    cfg = cfg or RandomizationConfig()
    sc = sc or S.SceneConfig()
    rng = np.random.default_rng(seed)
    fixture_xy: dict[str, tuple[float, float]] = {}
    placed: list[tuple[np.ndarray, float]] = []
    for name in S.FIXTURE_NAMES:
        base = np.array(sc.fixture_pos[name], float)
        xy = base + rng.uniform(-cfg.fixture_noise, cfg.fixture_noise, 2)
        fixture_xy[name] = (float(xy[0]), float(xy[1]))
        placed.append((xy, S.FOOTPRINT[name]))
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    present = []
    sweep = drawer_sweep(fixture_xy["cabinet"], sc.drawer_travel)
    for name in S.OBJECT_NAMES:
        keep = cfg.object_keep_prob >= 1.0 or rng.uniform() < cfg.object_keep_prob
        if not keep:
            poses[name] = parked_pose(name)
            continue
        x0, y0, yaw0 = DEFAULT_OBJECT_XY_YAW[name]
        for _ in range(200):
            if cfg.shuffle_objects:
                (xa, xb), (ya, yb) = DR_TABLE_REGION
                xy = np.array([rng.uniform(xa, xb), rng.uniform(ya, yb)])
            else:
                xy = np.array([x0, y0]) + rng.uniform(-cfg.position_noise, cfg.position_noise, 2)
            retry = cfg.shuffle_objects or cfg.resample_overlaps
            if _free(xy, S.FOOTPRINT[name], placed, sweep) or not retry:
                break
        placed.append((xy, S.FOOTPRINT[name]))
        yaw = yaw0 + rng.uniform(-cfg.yaw_noise, cfg.yaw_noise)
        poses[name] = (np.array([xy[0], xy[1], resting_height(name, sc) + 0.001]), yaw_quat(yaw))
        present.append(name)
    n_dis = int(rng.integers(0, cfg.max_distractors + 1)) if cfg.max_distractors > 0 else 0
    for k, name in enumerate(S.DISTRACTOR_NAMES):
        if k >= n_dis:
            poses[name] = parked_pose(name)
            continue
        (xa, xb), (ya, yb) = DR_TABLE_REGION
        for _ in range(200):
            xy = np.array([rng.uniform(xa, xb + 0.1), rng.uniform(ya - 0.1, yb + 0.1)])
            if _free(xy, S.FOOTPRINT[name], placed, sweep):
                break
        placed.append((xy, S.FOOTPRINT[name]))
        poses[name] = (
            np.array([xy[0], xy[1], resting_height(name, sc) + 0.001]),
            yaw_quat(rng.uniform(-math.pi, math.pi)),
        )
    rgba: dict[str, np.ndarray] = {}
    if cfg.color_jitter > 0:
        for geom in (*S.OBJECT_NAMES, *S.DISTRACTOR_NAMES, "table", "box_bottom"):
            delta = rng.uniform(-cfg.color_jitter, cfg.color_jitter, 4)
            delta[3] = 0.0
            rgba[geom] = delta
    return Layout(
        object_poses=poses,
        fixture_xy=fixture_xy,
        drawer_opening=float(rng.uniform(*cfg.initial_drawer_open)),
        arm_qpos=S.HOME_QPOS + rng.uniform(-cfg.arm_noise, cfg.arm_noise, 7),
        rgba_offsets=rgba,
        light_scale=float(1.0 + rng.uniform(-cfg.light_jitter, cfg.light_jitter)),
        light_dir_offset=rng.uniform(-cfg.light_jitter, cfg.light_jitter, 3),
        camera_offset=rng.uniform(-cfg.camera_jitter, cfg.camera_jitter, 3),
        present=tuple(present),
    )


def goal_layout(sc: S.SceneConfig | None = None, drawer_opening: float = 0.16) -> Layout:
    """The paper's goal scene (Fig. "exp setup" (b)), objects placed by hand."""
    sc = sc or S.SceneConfig()
    fixture_xy = dict(sc.fixture_pos)
    cx, cy = fixture_xy["cabinet"]
    front_x = cx - S.CAB_DEPTH / 2 - drawer_opening  # drawer front face when open
    grape = np.array([front_x + S.DRAWER_WALL + 0.05, cy, 0.019 + sc.grape_radius + 0.001])
    bx, by = fixture_xy["box"]
    avocado = np.array([bx, by, 0.006 + sc.avocado_half[2] + 0.002])
    upright = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])  # y -> z
    rx, ry = fixture_xy["red_cup"]
    marker = np.array([rx, ry, 0.008 + sc.marker_half_length + sc.marker_radius + 0.002])
    ux, uy = fixture_xy["blue_cup"]
    toothpaste = np.array([ux, uy, 0.008 + sc.toothpaste_half[0] + 0.002])
    poses = {
        "grape": (grape, np.array([1.0, 0, 0, 0])),
        "avocado": (avocado, yaw_quat(0.4)),
        "marker": (marker, upright),
        "toothpaste": (toothpaste, upright),
    }
    for name in S.DISTRACTOR_NAMES:
        poses[name] = parked_pose(name)
    return Layout(object_poses=poses, fixture_xy=fixture_xy, drawer_opening=drawer_opening)
