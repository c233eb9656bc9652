"""MJCF of the scene-recovery table (paper Sec. 5.1, Fig. "exp setup", Appendix "Setup").

A Franka Panda (arm + parallel hand, meshes from ``gymnasium-robotics``' ``kitchen_franka``
assets, located through the installed package, never copied) stands on a table with a drawer
cabinet, an open box, a red cup, a blue cup, a grape, an avocado, a marker pen and a toothpaste
tube. The arm is driven by joint-velocity commands through MuJoCo ``intvelocity`` actuators (the
actuator integrates the commanded velocity into a position target clamped to the joint range and
servos onto it), the gripper by one position target (0 open .. 1 closed) applied to both fingers.

World frame: robot base at the origin, table top at ``z = 0``, the robot faces ``+x``.

What stands on the table (each thing's body, footprint, poses, state rows) is registered in
:mod:`assistron.sim.objects`; :func:`build_mjcf` adds every registered object's body.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from assistron.core.robot_specs import KITCHEN_FRANKA_ARM_JOINTS, PANDA, kitchen_franka_dir
from assistron.errors import ConfigError
from assistron.sim import objects

#: The TCP workspace box of the simulated cell (robot base frame, metres): over the table top
#: (x -0.14..1.10, y -0.75..0.75, top at z = 0), away from the robot's own base. The safety
#: filter of every system built on this scene uses it (assistron.assembly.system.build_system).
WORKSPACE_LOWER: tuple[float, float, float] = (0.05, -0.75, 0.01)
WORKSPACE_UPPER: tuple[float, float, float] = (1.05, 0.75, 0.9)
#: Arm joint names (7) in actuator order.
ARM_JOINTS = KITCHEN_FRANKA_ARM_JOINTS
FINGER_JOINTS: tuple[str, ...] = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
#: Camera names: the fixed exterior ("left") camera and the hand-mounted wrist camera.
EXTERIOR_CAMERA = "exterior"
WRIST_CAMERA = "wrist"
OVERVIEW_CAMERA = "overview"
#: Site at the tool centre point, between the fingertip pads.
TCP_SITE = "tcp"

#: Franka Panda joint velocity limits (rad/s): :data:`assistron.core.robot_specs.PANDA`'s.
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
    # xy of the fixtures' base centres (metres); default: the registered fixtures' own
    fixture_pos: dict[str, tuple[float, float]] = field(default_factory=objects.default_fixture_xy)

    @property
    def timestep(self) -> float:
        """Physics timestep so that ``substeps`` steps make one control period."""
        return 1.0 / (self.control_hz * self.substeps)


franka_assets_dir = kitchen_franka_dir
"""The Franka MJCF + meshes: :func:`assistron.core.robot_specs.kitchen_franka_dir`."""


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
    """The gymnasium-robotics Panda chain with gravity compensation, a tcp site, wrist camera.

    The same files and joints as the teleop IK model (:func:`assistron.teleop.panda.load_panda`,
    which includes them unmodified with its tcp at the file's ``end_effector``, 0.21 m); here
    the chain is adapted for the table: gravcomp, flat fingertip pads, the tcp 0.225 m along the
    flange (between the pads), the wrist camera and its housing."""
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


_DEFAULTS = """<default>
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
</default>"""
"""Joint, geom and contact defaults of the arm, the fixtures and the free objects."""


def _assets(cfg: SceneConfig) -> str:
    """The Franka meshes (collision hulls drawn in place of the visual meshes, if asked) and the
    floor and table materials."""
    assets_xml = (franka_assets_dir() / "assets.xml").read_text()
    mesh_lines = [
        line.strip() for line in assets_xml.splitlines() if line.strip().startswith("<mesh ")
    ]
    if cfg.render_meshes == "collision":
        mesh_lines = [ln.replace('file="visual/', 'file="collision/') for ln in mesh_lines]
    return f"""<asset>
{chr(10).join(mesh_lines)}
<texture name="floor_tex" type="2d" builtin="checker" rgb1="0.35 0.35 0.38" rgb2="0.30 0.30 0.33"
 width="256" height="256"/>
<material name="floor_mat" texture="floor_tex" texrepeat="8 8"/>
<texture name="table_tex" type="2d" builtin="flat" rgb1="0.88 0.86 0.82" width="16" height="16"/>
<material name="table_mat" texture="table_tex" specular="0.1"/>
</asset>"""


def _cameras() -> str:
    """The exterior (``left``) camera and the overview camera."""
    ext_eye = np.array([0.05, 0.66, 0.76])
    ext_xy = lookat_xyaxes(ext_eye, np.array([0.58, -0.05, 0.04]))
    over_eye = np.array([1.55, 0.0, 0.95])
    over_xy = lookat_xyaxes(over_eye, np.array([0.45, 0.0, 0.05]))
    return (
        f'<camera name="{EXTERIOR_CAMERA}" pos="{ext_eye[0]} {ext_eye[1]} {ext_eye[2]}" '
        f'xyaxes="{ext_xy}" fovy="55"/>\n'
        f'<camera name="{OVERVIEW_CAMERA}" pos="{over_eye[0]} {over_eye[1]} {over_eye[2]}" '
        f'xyaxes="{over_xy}" fovy="50"/>'
    )


_TABLE = """<geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.76" material="floor_mat"
 contype="1" conaffinity="3"/>
<geom name="table" type="box" size="0.62 0.75 0.02" pos="0.48 0 -0.02" material="table_mat"
 contype="1" conaffinity="3" friction="0.8 0.01 0.001"/>
<geom name="table_leg0" type="box" size="0.03 0.03 0.37" pos="1.05 0.70 -0.41" rgba=".3 .3 .3 1"
 contype="0" conaffinity="0"/>
<geom name="table_leg1" type="box" size="0.03 0.03 0.37" pos="1.05 -0.70 -0.41" rgba=".3 .3 .3 1"
 contype="0" conaffinity="0"/>
<geom name="robot_plate" type="cylinder" size="0.11 0.004" pos="0 0 0.004" rgba=".2 .2 .2 1"
 contype="0" conaffinity="0"/>"""
"""The floor, the table top (its geom ``table``, colour-jittered by domain randomization), two
legs and the robot's base plate."""


def _world(cfg: SceneConfig) -> str:
    """Lights, the table, cameras, the arm and every registered object's body (fixtures, task
    objects, distractors: :mod:`assistron.sim.objects`)."""
    shadow = "true" if cfg.shadows else "false"
    lights = (
        '<light name="key" pos="0.4 0.3 2.0" dir="0 0 -1" directional="true" '
        f'diffuse="0.55 0.55 0.55"\n castshadow="{shadow}"/>\n'
        '<light name="fill" pos="1.5 -1 1.5" dir="-1 0.6 -0.8" directional="true"\n'
        ' diffuse="0.25 0.25 0.25" castshadow="false"/>'
    )
    bodies = [o.body(cfg) for o in objects.of_kind()]  # fixtures, task objects, distractors
    return "\n".join([lights, _TABLE, _cameras(), _arm_chain(cfg), *bodies])


def build_mjcf(cfg: SceneConfig | None = None) -> str:
    """The complete scene as an MJCF string (meshes referenced from the installed package)."""
    cfg = cfg or SceneConfig()
    mesh_dir = franka_assets_dir() / "meshes"
    if cfg.render_meshes not in ("collision", "visual"):
        raise ConfigError("SceneConfig.render_meshes must be 'collision' or 'visual'")
    shadow = "2048" if cfg.shadows else "0"
    return f"""<mujoco model="assistron_scene_recovery">
<compiler angle="radian" meshdir="{mesh_dir}" autolimits="true"/>
<option timestep="{cfg.timestep:.6f}" integrator="implicitfast" cone="elliptic" impratio="5"/>
<visual><quality shadowsize="{shadow}" offsamples="0"/><global offwidth="640" offheight="480"/>
<headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/></visual>
{_assets(cfg)}
{_DEFAULTS}
<worldbody>
{_world(cfg)}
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
