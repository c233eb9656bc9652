"""MJCF of the scene-recovery table (paper Sec. 5.1, Fig. "exp setup", Appendix "Setup").

A Franka Panda (arm + parallel hand, meshes from ``gymnasium-robotics``' ``kitchen_franka``
assets, located through the installed package, never copied) stands on a table with a drawer
cabinet, an open box, a red cup, a blue cup, a grape, an avocado, a marker pen and a toothpaste
tube. The arm is driven by joint-velocity commands through MuJoCo ``intvelocity`` actuators (the
actuator integrates the commanded velocity into a position target clamped to the joint range and
servos onto it), the gripper by one position target (0 open .. 1 closed) applied to both fingers.

World frame: robot base at the origin, table top at ``z = 0``, the robot faces ``+x``.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from assistron.robot_specs import PANDA

#: Names of the movable (free-joint) task objects, in the order used by ``object_poses``.
OBJECT_NAMES: tuple[str, ...] = ("grape", "avocado", "marker", "toothpaste")
#: Names of the free distractor bodies (parked off the table unless domain randomization uses them).
DISTRACTOR_NAMES: tuple[str, ...] = ("distractor0", "distractor1", "distractor2")
#: Footprint radius (m) of each object and fixture on the table: for non-overlapping scene
#: sampling (:mod:`assistron.sim.randomization`) and the expert's grasp clearance.
FOOTPRINT: dict[str, float] = {
    "grape": 0.02, "avocado": 0.05, "marker": 0.07, "toothpaste": 0.08,
    "distractor0": 0.04, "distractor1": 0.04, "distractor2": 0.04,
    "cabinet": 0.21, "box": 0.13, "red_cup": 0.06, "blue_cup": 0.06,
}  # fmt: skip
#: The TCP workspace box of the simulated cell (robot base frame, metres): over the table top
#: (x -0.14..1.10, y -0.75..0.75, top at z = 0), away from the robot's own base. The safety
#: filter of every system built on this scene uses it (assistron.system.build_system).
WORKSPACE_LOWER: tuple[float, float, float] = (0.05, -0.75, 0.01)
WORKSPACE_UPPER: tuple[float, float, float] = (1.05, 0.75, 0.9)
#: Fixed (welded) receptacles whose pose can still be randomized through ``model.body_pos``.
FIXTURE_NAMES: tuple[str, ...] = ("cabinet", "box", "red_cup", "blue_cup")
#: Arm joint names (7) in actuator order.
ARM_JOINTS: tuple[str, ...] = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS: tuple[str, ...] = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
#: Camera names: the fixed exterior ("left") camera and the hand-mounted wrist camera.
EXTERIOR_CAMERA = "exterior"
WRIST_CAMERA = "wrist"
OVERVIEW_CAMERA = "overview"
#: Site at the tool centre point, between the fingertip pads.
TCP_SITE = "tcp"
DRAWER_JOINT = "drawer_slide"

#: Franka Panda joint velocity limits (rad/s): :data:`assistron.robot_specs.PANDA`'s.
JOINT_VELOCITY_LIMITS = np.array(PANDA.velocity_limits)
#: Finger travel (m) per finger: 0.04 open .. 0 closed.
FINGER_TRAVEL = 0.04
#: Home configuration: gripper pointing down above the table centre.
HOME_QPOS = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 0.3294, 0.0])


@dataclass(frozen=True)
class SceneConfig:
    """Geometry of the table objects; sizes close to the real ones (metres)."""

    control_hz: float = 15.0
    substeps: int = 16
    drawer_travel: float = 0.20
    cup_inner_radius: float = 0.045
    cup_height: float = 0.10
    cup_wall: float = 0.006
    cup_segments: int = 12
    box_inner_half: float = 0.085
    box_height: float = 0.07
    grape_radius: float = 0.011
    avocado_half: tuple[float, float, float] = (0.048, 0.033, 0.033)
    marker_radius: float = 0.011
    marker_half_length: float = 0.055
    toothpaste_half: tuple[float, float, float] = (0.07, 0.019, 0.013)
    shadows: bool = False
    # "collision": draw the arm with its low-poly collision hulls (~3k triangles, 3x faster
    # offscreen rendering on the CPU, indistinguishable at 224 px); "visual": the 134k-triangle
    # visual meshes.
    render_meshes: str = "collision"
    extra_cameras: bool = True
    fixture_pos: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict(DEFAULT_FIXTURES)
    )

    @property
    def timestep(self) -> float:
        """Physics timestep so that ``substeps`` steps make one control period."""
        return 1.0 / (self.control_hz * self.substeps)


#: Paper-like layout (xy of the fixtures' base centres, metres).
DEFAULT_FIXTURES: dict[str, tuple[float, float]] = {
    "cabinet": (0.67, 0.33),
    "box": (0.60, -0.33),
    "red_cup": (0.76, 0.08),
    "blue_cup": (0.76, -0.10),
}

# Drawer cabinet geometry (cabinet frame = centre of its footprint, on the table).
CAB_DEPTH, CAB_WIDTH, CAB_HEIGHT, CAB_WALL = 0.30, 0.28, 0.13, 0.01
DRAWER_DEPTH, DRAWER_WIDTH, DRAWER_HEIGHT, DRAWER_WALL = 0.28, 0.24, 0.085, 0.008
# Vertical bar pull on the drawer front (grasped from above, fingers on either side).
HANDLE_STANDOFF, HANDLE_RADIUS, HANDLE_HALF_LEN, HANDLE_Z = 0.05, 0.008, 0.032, 0.068


def franka_assets_dir() -> Path:
    """Directory of the Franka MJCF + meshes shipped by ``gymnasium-robotics``."""
    # find_spec locates the package without importing it (its import prints warnings).
    spec = importlib.util.find_spec("gymnasium_robotics")
    roots = list(spec.submodule_search_locations or []) if spec else []
    path = Path(roots[0] if roots else "/nonexistent") / "envs/assets/kitchen_franka/franka_assets"
    if not (path / "chain.xml").is_file():
        raise FileNotFoundError(
            f"Franka assets not found at {path}; install gymnasium-robotics>=1.4 "
            "(pip install gymnasium-robotics)"
        )
    return path


def lookat_xyaxes(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> str:
    """MJCF ``xyaxes`` of a camera at ``eye`` looking at ``target`` (camera looks along -z)."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float)
    fwd = np.asarray(target, float) - np.asarray(eye, float)
    fwd /= np.linalg.norm(fwd)
    x = np.cross(fwd, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    return " ".join(f"{v:.5f}" for v in (*x, *y))


def _arm_chain(cfg: SceneConfig) -> str:
    """The gymnasium-robotics Panda chain with gravity compensation, a tcp site, wrist camera."""
    text = (franka_assets_dir() / "chain.xml").read_text()
    start = text.index("<mujocoinclude>") + len("<mujocoinclude>")
    text = text[start : text.index("</mujocoinclude>")]
    for prefix in ("panda0_link", "panda0_leftfinger", "panda0_rightfinger"):
        text = text.replace(f'<body name="{prefix}', f'<body gravcomp="1" name="{prefix}')
    # Wrist camera: on the side of the hand (perpendicular to the finger travel), tilted to look
    # past the fingertips, as DROID's wrist camera. Link-7 frame: +z points out of the flange.
    side = np.array([math.sqrt(0.5), -math.sqrt(0.5), 0.0])
    eye = 0.075 * side + np.array([0.0, 0.0, 0.115])
    target = np.array([0.0, 0.0, 0.42])
    xyaxes = lookat_xyaxes(eye, target, up=side)
    extra = (
        f'<site name="{TCP_SITE}" pos="0 0 0.225" size="0.006" rgba="1 0 0 0" '
        'euler="0 0 -0.785398" group="4"/>\n'
        f'<camera name="{WRIST_CAMERA}" pos="{eye[0]:.4f} {eye[1]:.4f} {eye[2]:.4f}" '
        f'xyaxes="{xyaxes}" fovy="80"/>\n'
        '<geom type="box" size="0.018 0.025 0.012" '
        f'pos="{eye[0] * 0.95:.4f} {eye[1] * 0.95:.4f} {eye[2] - 0.01:.4f}" '
        'euler="0 0 -0.785398" rgba="0.15 0.15 0.15 1" contype="0" conaffinity="0" mass="0"/>\n'
    )
    # Flat fingertip pads instead of the capsule stacks: a capsule pad squeezes a thin round
    # object (marker) out toward the fingertip, a flat pad holds it.
    lines = [ln for ln in text.splitlines() if 'type="capsule"' not in ln]
    text = "\n".join(lines)
    for side, sign in (("leftfinger", 1), ("rightfinger", -1)):
        marker = f'name="panda0_{side}"'
        i = text.index(marker)
        j = text.index("\n", text.index("<joint", i))
        pad = (
            f'\n<geom name="{side}_pad" type="box" size="0.0095 0.006 0.031" '
            f'pos="0 {sign * 0.006} 0.059"/>'
        )
        text = text[:j] + pad + text[j:]
    anchor = "<site name='end_effector'"
    text = text.replace(anchor, extra + anchor + ' group="4" rgba="0 0 0 0"')
    return text


def _cup(name: str, rgba: str, cfg: SceneConfig) -> str:
    """Hollow cup from a disc bottom and ``cup_segments`` wall boxes."""
    r, h, w, n = cfg.cup_inner_radius, cfg.cup_height, cfg.cup_wall, cfg.cup_segments
    x, y = cfg.fixture_pos[name]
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


def _box(cfg: SceneConfig) -> str:
    """Open cardboard box: bottom and four walls."""
    x, y = cfg.fixture_pos["box"]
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


def _cabinet(cfg: SceneConfig) -> str:
    """Drawer cabinet; the drawer slides toward the robot (-x) on ``drawer_slide``."""
    x, y = cfg.fixture_pos["cabinet"]
    d, wd, h, t = CAB_DEPTH / 2, CAB_WIDTH / 2, CAB_HEIGHT, CAB_WALL
    wood = "0.55 0.38 0.24 1"
    front = "0.82 0.80 0.74 1"
    dd, dw, dh, dt = DRAWER_DEPTH / 2, DRAWER_WIDTH / 2, DRAWER_HEIGHT, DRAWER_WALL
    dz = 0.012  # drawer bottom height above the table
    fx = -d  # drawer front face plane when closed (cabinet frame)
    hx = fx - HANDLE_STANDOFF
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
    # Drawer body frame: its front face plane at x=0 (cabinet frame x = fx when closed).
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
    drawer = (
        f'<body name="drawer" pos="{fx} 0 0">\n'
        f'<joint name="{DRAWER_JOINT}" type="slide" axis="-1 0 0" range="0 {cfg.drawer_travel}" '
        'damping="4" frictionloss="0.3" armature="0.05" limited="true"/>\n'
        '<inertial pos="0.14 0 0.04" mass="0.6" diaginertia="0.005 0.005 0.005"/>\n'
        + "\n".join(dr)
        + "\n</body>"
    )
    return f'<body name="cabinet" pos="{x} {y} 0">\n' + "\n".join(cab) + "\n" + drawer + "\n</body>"


def _objects(cfg: SceneConfig) -> str:
    """Free task objects and distractors (placed by the env at reset through ``qpos``)."""
    ax, ay, az = cfg.avocado_half
    tx, ty, tz = cfg.toothpaste_half
    objs = [
        f'<body name="grape" pos="0.4 0.1 {cfg.grape_radius}"><freejoint name="grape_free"/>'
        f'<geom name="grape" type="sphere" size="{cfg.grape_radius}" mass="0.007" '
        'rgba="0.42 0.12 0.45 1" class="object" condim="6" friction="1.0 0.01 0.002"/></body>',
        f'<body name="avocado" pos="0.4 -0.2 {az}"><freejoint name="avocado_free"/>'
        f'<geom name="avocado" type="ellipsoid" size="{ax} {ay} {az}" mass="0.17" '
        'rgba="0.18 0.30 0.10 1" class="object"/></body>',
        f'<body name="marker" pos="0.45 0.0 {cfg.marker_radius}"><freejoint name="marker_free"/>'
        f'<geom name="marker" type="capsule" size="{cfg.marker_radius} {cfg.marker_half_length}" '
        'euler="1.5708 0 0" mass="0.015" rgba="0.05 0.05 0.05 1" class="object"/>'
        f'<geom name="marker_cap" type="cylinder" size="{cfg.marker_radius + 0.0005} 0.02" '
        f'pos="0 {cfg.marker_half_length - 0.01} 0" euler="1.5708 0 0" mass="0.002" '
        'rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/></body>',
        f'<body name="toothpaste" pos="0.36 0.0 {tz}"><freejoint name="toothpaste_free"/>'
        f'<geom name="toothpaste" type="box" size="{ty} {tx} {tz}" mass="0.10" '
        'rgba="0.92 0.92 0.95 1" class="object"/>'
        f'<geom name="toothpaste_cap" type="cylinder" size="0.011 0.01" pos="0 {tx + 0.009} 0" '
        'euler="1.5708 0 0" mass="0.003" rgba="0.85 0.1 0.1 1" class="object"/></body>',
    ]
    shapes = (("box", "0.025 0.025 0.025"), ("cylinder", "0.025 0.04"), ("sphere", "0.03"))
    for k, (kind, size) in enumerate(shapes):
        objs.append(
            f'<body name="distractor{k}" pos="{-2.0 - 0.15 * k} 2.6 -0.70">'
            f'<freejoint name="distractor{k}_free"/><geom name="distractor{k}" type="{kind}" '
            f'size="{size}" mass="0.08" rgba="0.8 0.6 0.2 1" class="object"/></body>'
        )
    return "\n".join(objs)


def _actuators() -> str:
    """Joint-velocity (intvelocity) arm actuators and a single gripper command on both fingers."""
    gains = (1500, 1500, 1500, 1500, 600, 600, 400)
    forces = (87, 87, 87, 87, 12, 12, 12)
    lines = []
    for k, (joint, kp, f) in enumerate(zip(ARM_JOINTS, gains, forces, strict=True)):
        v = JOINT_VELOCITY_LIMITS[k]
        lines.append(
            f'<intvelocity name="act_joint{k + 1}" joint="{joint}" kp="{kp}" kv="{kp / 15:.1f}" '
            f'ctrlrange="{-v} {v}" forcerange="{-f * 3} {f * 3}" inheritrange="1"/>'
        )
    # Gripper: ctrl in [0, 1] (0 open .. 1 closed) maps to finger position 0.04*(1-ctrl).
    for k, joint in enumerate(FINGER_JOINTS):
        lines.append(
            f'<general name="act_finger{k + 1}" joint="{joint}" ctrlrange="0 1" ctrllimited="true" '
            f'gainprm="{-1200 * FINGER_TRAVEL}" biastype="affine" '
            f'biasprm="{1200 * FINGER_TRAVEL} -1200 -30" forcerange="-40 40"/>'
        )
    return "<actuator>\n" + "\n".join(lines) + "\n</actuator>"


def build_mjcf(cfg: SceneConfig | None = None) -> str:
    """The complete scene as an MJCF string (meshes referenced from the installed package)."""
    cfg = cfg or SceneConfig()
    mesh_dir = franka_assets_dir() / "meshes"
    assets_xml = (franka_assets_dir() / "assets.xml").read_text()
    if cfg.render_meshes not in ("collision", "visual"):
        raise ValueError("SceneConfig.render_meshes must be 'collision' or 'visual'")
    mesh_lines = [
        line.strip() for line in assets_xml.splitlines() if line.strip().startswith("<mesh ")
    ]
    if cfg.render_meshes == "collision":
        mesh_lines = [ln.replace('file="visual/', 'file="collision/') for ln in mesh_lines]
    ext_eye = np.array([0.05, 0.66, 0.76])
    ext_xy = lookat_xyaxes(ext_eye, np.array([0.58, -0.05, 0.04]))
    over_eye = np.array([1.55, 0.0, 0.95])
    over_xy = lookat_xyaxes(over_eye, np.array([0.45, 0.0, 0.05]))
    shadow = "2048" if cfg.shadows else "0"
    cams = (
        f'<camera name="{EXTERIOR_CAMERA}" pos="{ext_eye[0]} {ext_eye[1]} {ext_eye[2]}" '
        f'xyaxes="{ext_xy}" fovy="55"/>\n'
        f'<camera name="{OVERVIEW_CAMERA}" pos="{over_eye[0]} {over_eye[1]} {over_eye[2]}" '
        f'xyaxes="{over_xy}" fovy="50"/>'
    )
    return f"""<mujoco model="assistron_scene_recovery">
<compiler angle="radian" meshdir="{mesh_dir}" autolimits="true"/>
<option timestep="{cfg.timestep:.6f}" integrator="implicitfast" cone="elliptic" impratio="5"/>
<visual><quality shadowsize="{shadow}" offsamples="0"/><global offwidth="640" offheight="480"/>
<headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/></visual>
<asset>
{chr(10).join(mesh_lines)}
<texture name="floor_tex" type="2d" builtin="checker" rgb1="0.35 0.35 0.38" rgb2="0.30 0.30 0.33"
 width="256" height="256"/>
<material name="floor_mat" texture="floor_tex" texrepeat="8 8"/>
<texture name="table_tex" type="2d" builtin="flat" rgb1="0.88 0.86 0.82" width="16" height="16"/>
<material name="table_mat" texture="table_tex" specular="0.1"/>
</asset>
<default>
  <default class="panda">
    <joint pos="0 0 0" axis="0 0 1" limited="true"/>
    <default class="panda_viz">
      <geom contype="0" conaffinity="0" group="0" type="mesh" rgba=".95 .99 .92 1" mass="0"/>
    </default>
    <default class="panda_col">
      <geom contype="2" conaffinity="1" group="3" type="mesh" rgba=".5 .6 .7 1"/>
    </default>
    <default class="panda_arm"><joint damping="2" armature="0.1"/></default>
    <default class="panda_forearm"><joint damping="1" armature="0.05"/></default>
    <default class="panda_finger">
      <joint damping="20" armature="0.5"/>
      <geom friction="1.5 0.05 0.001" solref="0.008 1" solimp="0.95 0.99 0.001" margin="0.001"
       rgba="0.5 0.6 0.7 .4" contype="2" conaffinity="1" condim="4" group="3" priority="1"/>
    </default>
  </default>
  <default class="fixture">
    <geom contype="1" conaffinity="3" condim="3" friction="0.8 0.01 0.001" solref="0.01 1"/>
  </default>
  <default class="object">
    <geom contype="1" conaffinity="3" condim="4" friction="1.0 0.01 0.001" solref="0.01 1"
     solimp="0.95 0.99 0.001" margin="0.0005"/>
  </default>
</default>
<worldbody>
<light name="key" pos="0.4 0.3 2.0" dir="0 0 -1" directional="true" diffuse="0.55 0.55 0.55"
 castshadow="{"true" if cfg.shadows else "false"}"/>
<light name="fill" pos="1.5 -1 1.5" dir="-1 0.6 -0.8" directional="true"
 diffuse="0.25 0.25 0.25" castshadow="false"/>
<geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.76" material="floor_mat"
 contype="1" conaffinity="3"/>
<geom name="table" type="box" size="0.62 0.75 0.02" pos="0.48 0 -0.02" material="table_mat"
 contype="1" conaffinity="3" friction="0.8 0.01 0.001"/>
<geom name="table_leg0" type="box" size="0.03 0.03 0.37" pos="1.05 0.70 -0.41" rgba=".3 .3 .3 1"
 contype="0" conaffinity="0"/>
<geom name="table_leg1" type="box" size="0.03 0.03 0.37" pos="1.05 -0.70 -0.41" rgba=".3 .3 .3 1"
 contype="0" conaffinity="0"/>
<geom name="robot_plate" type="cylinder" size="0.11 0.004" pos="0 0 0.004" rgba=".2 .2 .2 1"
 contype="0" conaffinity="0"/>
{cams}
{_arm_chain(cfg)}
{_cabinet(cfg)}
{_box(cfg)}
{_cup("red_cup", "0.80 0.10 0.10 1", cfg)}
{_cup("blue_cup", "0.12 0.25 0.80 1", cfg)}
{_objects(cfg)}
</worldbody>
<contact>
  <exclude body1="panda0_link0" body2="panda0_link1"/>
</contact>
{_actuators()}
</mujoco>
"""


def build_model(cfg: SceneConfig | None = None):
    """Compile the scene into an ``mujoco.MjModel``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    cfg = cfg or SceneConfig()
    return mujoco.MjModel.from_xml_string(build_mjcf(cfg))
