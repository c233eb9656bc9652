"""Gymnasium environment of the scene-recovery table (id ``assistron/SceneRecovery-v0``).

Observation (``dict``):
    ``exterior_image``, ``wrist_image``: (H, W, 3) uint8 from the cameras ``exterior`` and
        ``wrist`` (224x224 by default; ``EnvConfig.camera_sizes`` sets one camera's own size).
        A camera switched off in :class:`EnvConfig` yields zeros.
    ``joint_position``: (7,) float32 arm joint angles (rad).
    ``gripper_position``: (1,) float32, 0 open .. 1 closed (measured from the fingers).
    ``object_poses``: (N, 7) float32, PRIVILEGED (for scripted experts / simulated users only,
        never for a policy): one row per registered state row
        (:func:`assistron.sim.objects.state_row_names`: grape, avocado, marker, toothpaste, then
        the drawer handle, whose quaternion is the drawer's), each ``x y z qw qx qy qz`` in the
        world frame; :attr:`SceneRecoveryEnv.pose_row_names` holds the env's own.
Action: (8,) = 7 joint velocities (rad/s, DROID convention) + 1 gripper position target
    (0 open .. 1 closed), applied for one 15 Hz control period with physics substeps inside.
Reward: increment of partial success, so an episode's return is its final partial success.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from assistron.errors import ConfigError
from assistron.sim import objects, scene, subtasks, tasks
from assistron.sim.randomization import Layout, RandomizationConfig, goal_layout, sample_layout
from assistron.util.gl import before_gl_context


@dataclass
class EnvConfig:
    """Environment settings. Cameras off give zero images (and much faster steps)."""

    image_size: int = 224
    render_exterior: bool = True
    render_wrist: bool = True
    seed: int | None = None
    max_episode_seconds: float = 420.0  # paper: a run is cut at 7 minutes
    scene: scene.SceneConfig = field(default_factory=scene.SceneConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    tasks: tasks.TaskConfig = field(default_factory=tasks.TaskConfig)
    terminate_on_success: bool = True
    warnings_end_episode: bool = True  # a MuJoCo warning (bad qacc, full buffers) ends it
    # render a camera only when its image is read (LazyObservation): the loop reads images only
    # on the ticks that plan a chunk or run the detector, so most ticks render nothing
    lazy_images: bool = False
    # per observation key (``exterior_image``, ``wrist_image``): render that camera at this
    # size instead of ``image_size`` (the size its consumers read it at; the system builder's
    # ``render_at="consumer"``); a camera not named here renders at ``image_size``
    camera_sizes: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key, n in self.camera_sizes.items():
            if key not in CAMERA_KEYS:
                names = ", ".join(CAMERA_KEYS)
                raise ConfigError(f"EnvConfig.camera_sizes names {key!r}; the cameras are {names}")
            if not (isinstance(n, int) and 16 <= n <= 480):  # the offscreen buffer's height
                raise ConfigError(
                    f"EnvConfig.camera_sizes[{key!r}] must be 16..480 pixels; got {n}"
                )

    def size_of(self, key: str) -> int:
        """The size (pixels, square) the camera of observation key ``key`` renders at."""
        return int(self.camera_sizes.get(key, self.image_size))


CAMERA_KEYS = ("exterior_image", "wrist_image")
"""The observation keys of the two cameras."""


@dataclass(frozen=True)
class EnvSnapshot:
    """:meth:`SceneRecoveryEnv.snapshot`: the MuJoCo integration state
    (``mjSTATE_INTEGRATION``), the control steps taken and whether the gripper is commanded
    closed."""

    state: np.ndarray
    steps: int
    gripper_closed: bool


class LazyObservation(Mapping):
    """An observation whose camera images are rendered on first access.

    Reading an image after the env has stepped (or reset) again raises: the scene it would show
    is gone. Read what you need (e.g. for recording) before the next ``step``.
    """

    def __init__(self, values: dict[str, Any], images: dict[str, Any], fresh: Any) -> None:
        self._values, self._images, self._fresh = values, images, fresh

    def __getitem__(self, key: str) -> Any:
        if key in self._values:
            return self._values[key]
        if key not in self._images:
            raise KeyError(key)
        if not self._fresh():
            raise RuntimeError(
                f"observation image {key!r} read after the env stepped: read images before the "
                "next step (or use EnvConfig(lazy_images=False))"
            )
        image = self._images.pop(key)()
        self._values[key] = image
        return image

    def __iter__(self):
        yield from [*self._values, *self._images]  # a snapshot: reading renders an image

    def __len__(self) -> int:
        return len(self._values) + len(self._images)


class SceneRecoveryEnv(gym.Env):
    """Franka on the paper's table; see the module docstring for the spaces."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **kw):
        self.config = config or EnvConfig(**kw)
        if self.config.image_size < 16:
            raise ConfigError("EnvConfig.image_size must be >= 16 pixels")
        self.render_mode = render_mode
        self.model = scene.build_model(self.config.scene)
        self.data = mujoco.MjData(self.model)
        self.n_substeps = self.config.scene.substeps
        self.control_dt = 1.0 / self.config.scene.control_hz
        self.max_steps = round(self.config.max_episode_seconds / self.control_dt)
        m = self.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in scene.ARM_JOINTS])
        self._arm_vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in scene.ARM_JOINTS])
        self._finger_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in scene.FINGER_JOINTS])
        self._drawer_qadr = int(m.jnt_qposadr[m.joint(objects.DRAWER_JOINT).id])
        #: arm joint position limits (rad) of the model, lower and upper
        self.q_low = m.jnt_range[[m.joint(j).id for j in scene.ARM_JOINTS], 0].copy()
        self.q_high = m.jnt_range[[m.joint(j).id for j in scene.ARM_JOINTS], 1].copy()
        self._v_max = scene.JOINT_VELOCITY_LIMITS.copy()
        self._free_qadr = {
            n: int(m.jnt_qposadr[m.joint(f"{n}_free").id])
            for n in objects.object_names(objects.OBJECT, objects.DISTRACTOR)
        }
        self._pose_rows = objects.state_rows()  # the objects registered when the model was built
        #: names of the rows of ``object_poses``, in order
        self.pose_row_names: tuple[str, ...] = tuple(name for name, _ in self._pose_rows)
        self._base_rgba = m.geom_rgba.copy()
        self._base_light_diffuse = m.light_diffuse.copy()
        self._base_light_dir = m.light_dir.copy()
        self._base_cam_pos = m.cam_pos.copy()
        self._base_body_pos = m.body_pos.copy()
        self._renderer: mujoco.Renderer | None = None
        self._big_renderer: mujoco.Renderer | None = None
        self._sized: dict[int, mujoco.Renderer] = {}  # one per size of EnvConfig.camera_sizes

        def img(key: str) -> spaces.Box:
            n = self.config.size_of(key)
            return spaces.Box(0, 255, (n, n, 3), np.uint8)

        self.observation_space = spaces.Dict(
            {
                "exterior_image": img("exterior_image"),
                "wrist_image": img("wrist_image"),
                "joint_position": spaces.Box(
                    self.q_low.astype(np.float32), self.q_high.astype(np.float32), dtype=np.float32
                ),
                "gripper_position": spaces.Box(0.0, 1.0, (1,), np.float32),
                "object_poses": spaces.Box(-np.inf, np.inf, (len(self._pose_rows), 7), np.float32),
            }
        )
        low = np.concatenate([-self._v_max, [0.0]]).astype(np.float32)
        high = np.concatenate([self._v_max, [1.0]]).astype(np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        self.layout: Layout | None = None
        self._steps = 0
        self._generation = 0  # bumped by every observation (stale lazy images refuse to render)
        self._success = dict.fromkeys(subtasks.subtask_names(), False)
        self._gripper_closed = False
        self._contacts: tuple[str, ...] = ()
        if self.config.seed is not None:
            self.reset(seed=self.config.seed)

    # ----------------------------------------------------------------------------- scene set-up
    def apply_layout(self, layout: Layout) -> None:
        """Put the simulator in ``layout`` (objects, fixtures, appearance, arm), then forward."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        m.body_pos[:] = self._base_body_pos
        for name, (x, y) in layout.fixture_xy.items():
            m.body_pos[m.body(name).id, :2] = (x, y)
        for name, (pos, quat) in layout.object_poses.items():
            a = self._free_qadr[name]
            d.qpos[a : a + 3] = pos
            d.qpos[a + 3 : a + 7] = np.asarray(quat) / np.linalg.norm(quat)
        d.qpos[self._drawer_qadr] = layout.drawer_opening
        q = np.clip(layout.arm_qpos, self.q_low + 1e-3, self.q_high - 1e-3)
        d.qpos[self._arm_qadr] = q
        d.act[:7] = q  # intvelocity actuators integrate from the current joint angles
        d.qpos[self._finger_qadr] = scene.FINGER_TRAVEL * (1.0 - layout.gripper)
        d.ctrl[:] = 0.0
        d.ctrl[7:9] = layout.gripper
        m.geom_rgba[:] = self._base_rgba
        for geom, delta in layout.rgba_offsets.items():
            gid = m.geom(geom).id
            m.geom_rgba[gid] = np.clip(self._base_rgba[gid] + delta, 0.0, 1.0)
        m.light_diffuse[:] = np.clip(self._base_light_diffuse * layout.light_scale, 0, 1)
        ldir = self._base_light_dir + layout.light_dir_offset
        m.light_dir[:] = ldir / np.linalg.norm(ldir, axis=1, keepdims=True)
        m.cam_pos[:] = self._base_cam_pos
        m.cam_pos[m.camera(scene.EXTERIOR_CAMERA).id] += layout.camera_offset
        mujoco.mj_forward(m, d)
        self.layout = layout

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """New episode. ``options``: ``layout`` (a :class:`Layout`) or ``goal=True``."""
        super().reset(seed=seed)
        options = options or {}
        if "layout" in options:
            layout = options["layout"]
        elif options.get("goal"):
            layout = goal_layout(self.config.scene)
        else:
            if seed is None:
                seed = int(self.np_random.integers(0, 2**31 - 1))
            layout = sample_layout(seed, self.config.randomization, self.config.scene)
        self.apply_layout(layout)
        self._steps = 0
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self._good_state = np.empty(mujoco.mj_stateSize(self.model, kind))  # last finite state
        mujoco.mj_getState(self.model, self.data, self._good_state, kind)
        self._success = subtasks.evaluate(self.model, self.data, self.config.tasks)
        self._gripper_closed = layout.gripper > 0.5
        self._contacts = tasks.finger_contacts(self.model, self.data)
        return self._obs(), self._info(None, (), (), None)

    # ------------------------------------------------------------------------------ stepping
    def validate_action(self, action: Any) -> np.ndarray:
        """Shape/finite check; raises ``ValueError`` before any physics is run."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (8,):
            raise ValueError(
                "action must have shape (8,) = 7 joint velocities + 1 gripper target, "
                f"got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or Inf: {a}; reject it upstream (safety.py)")
        return a

    def step(self, action):
        a = self.validate_action(action)
        m, d = self.model, self.data
        q = d.qpos[self._arm_qadr]
        v = np.clip(a[:7], -self._v_max, self._v_max)
        # Joint position limits: never command a velocity that leaves the range in one period.
        v = np.clip(v, (self.q_low - q) / self.control_dt, (self.q_high - q) / self.control_dt)
        g = float(np.clip(a[7], 0.0, 1.0))
        d.ctrl[:7] = v
        d.ctrl[7:9] = g
        reason = self._physics_step()
        prev = sum(self._success.values())
        self._success = subtasks.evaluate(m, d, self.config.tasks)
        reward = 0.2 * (sum(self._success.values()) - prev)
        closed = g > 0.5
        grip_event = None
        if closed != self._gripper_closed:
            grip_event = "open->closed" if closed else "closed->open"
        self._gripper_closed = closed
        contacts = tasks.finger_contacts(m, d)
        started = tuple(c for c in contacts if c not in self._contacts)
        ended = tuple(c for c in self._contacts if c not in contacts)
        self._contacts = contacts
        terminated = reason is not None or (
            self.config.terminate_on_success and all(self._success.values())
        )
        if reason is None and all(self._success.values()):
            reason = "success" if self.config.terminate_on_success else None
        truncated = self._steps >= self.max_steps and not terminated
        if truncated:
            reason = "time_limit"
        return (
            self._obs(),
            reward,
            terminated,
            truncated,
            self._info(grip_event, started, ended, reason),
        )

    def _physics_step(self) -> str | None:
        """``n_substeps`` of physics; a non-finite state or a MuJoCo warning returns a reason and
        puts back the last finite state. A state already non-finite before the step (corrupted
        from outside) is never stepped: MuJoCo crashes the process on it."""
        m, d = self.model, self.data
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, kind))
        mujoco.mj_getState(m, d, state, kind)
        if not np.all(np.isfinite(state)):
            self._steps += 1
            self._restore(self._good_state)
            return "physics_nan"
        warn_before = int(d.warning.number.sum())  # one array read (not 7 wrappers)
        mujoco.mj_step(m, d, self.n_substeps)
        self._steps += 1
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            self._restore(state)
            return "physics_nan"
        if self.config.warnings_end_episode and int(d.warning.number.sum()) > warn_before:
            self._restore(state)
            return "physics_warning"
        # mj_step leaves the derived quantities (site poses, contacts, sensors: what the user,
        # the cameras and the sub-task predicates read) at the state before its last substep;
        # recompute them at the new state, so an observation is a function of the state alone
        # (a restored state then observes exactly as the stepped one did).
        mujoco.mj_forward(m, d)
        self._good_state = state
        return None

    def snapshot(self) -> EnvSnapshot:
        """Everything a step depends on besides the scene of the episode (``reset``'s layout):
        the MuJoCo integration state, the step count and the gripper state."""
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, kind))
        mujoco.mj_getState(self.model, self.data, state, kind)
        return EnvSnapshot(state, self._steps, self._gripper_closed)

    def restore(self, snap: EnvSnapshot) -> tuple[dict[str, Any] | LazyObservation, dict]:
        """Put back a :meth:`snapshot` of this episode's scene; the observation and info it
        gives, the same as when the snapshot was taken (no events: nothing happened)."""
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.asarray(snap.state, np.float64)
        if state.shape != (mujoco.mj_stateSize(self.model, kind),):
            raise ValueError(
                f"snapshot has {state.shape} values but this scene model needs "
                f"({mujoco.mj_stateSize(self.model, kind)},): it was taken of another scene"
            )
        self._restore(state)
        self._good_state = state.copy()
        self._steps = int(snap.steps)
        self._gripper_closed = bool(snap.gripper_closed)
        self._success = subtasks.evaluate(self.model, self.data, self.config.tasks)
        self._contacts = tasks.finger_contacts(self.model, self.data)
        return self._obs(), self._info(None, (), (), None)

    def shift_arm(self, delta: np.ndarray) -> None:
        """Move the arm's joints (and their servo targets) by ``delta`` (7,) rad, then forward:
        e.g. a 1e-9 rad nudge, to measure how far an episode depends on its last bits."""
        d = self.data
        d.qpos[self._arm_qadr] += np.asarray(delta, np.float64)
        d.act[:7] += np.asarray(delta, np.float64)
        mujoco.mj_forward(self.model, d)

    def _restore(self, state: np.ndarray) -> None:
        """Put back a finite state (the returned observation stays finite)."""
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)

    # --------------------------------------------------------------------------- observation
    def _renderer_for(self, size: tuple[int, int]) -> mujoco.Renderer:
        before_gl_context()
        if size == (self.config.image_size, self.config.image_size):
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, *size)
            return self._renderer
        if size[0] == size[1] and size[0] in self.config.camera_sizes.values():
            if size[0] not in self._sized:
                self._sized[size[0]] = mujoco.Renderer(self.model, *size)
            return self._sized[size[0]]
        big = self._big_renderer
        if big is None or (big.height, big.width) != size:
            if self._big_renderer is not None:
                self._big_renderer.close()
            self._big_renderer = mujoco.Renderer(self.model, *size)
        return self._big_renderer

    def render_camera(self, camera: str, height: int | None = None, width: int | None = None):
        """RGB image (uint8) of a named camera (``exterior``, ``wrist``, ``overview``)."""
        n = self.config.image_size
        r = self._renderer_for((height or n, width or n))
        r.update_scene(self.data, camera=camera)
        return r.render().copy()

    def object_poses(self) -> np.ndarray:
        """Privileged (N, 7) world poses, rows in :attr:`pose_row_names` order."""
        out = np.zeros((len(self._pose_rows), 7), np.float32)
        for k, (_, read) in enumerate(self._pose_rows):
            out[k, :3], out[k, 3:] = read(self.model, self.data)
        return out

    def object_pose_dict(self) -> dict[str, np.ndarray]:
        """Privileged poses by name (``x y z qw qx qy qz``), same content as ``object_poses``."""
        return dict(zip(self.pose_row_names, self.object_poses(), strict=True))

    def position_target(self) -> np.ndarray:
        """(7,) the arm actuators' integrated position targets (rad): the joints servo toward
        them and lag them by about a tenth of a second of motion."""
        return self.data.act[:7].copy()

    def gripper_position(self) -> float:
        """Measured gripper closure, 0 open .. 1 closed."""
        opening = self.data.qpos[self._finger_qadr].mean() / scene.FINGER_TRAVEL
        return float(np.clip(1.0 - opening, 0.0, 1.0))

    def _obs(self) -> dict[str, np.ndarray] | LazyObservation:
        self._generation += 1
        values: dict[str, Any] = {
            "joint_position": self.data.qpos[self._arm_qadr].astype(np.float32),
            "gripper_position": np.array([self.gripper_position()], np.float32),
            "object_poses": self.object_poses(),
        }
        cfg = self.config
        cams = {
            "exterior_image": (scene.EXTERIOR_CAMERA, cfg.render_exterior),
            "wrist_image": (scene.WRIST_CAMERA, cfg.render_wrist),
        }
        if not cfg.lazy_images:
            for key, (camera, on) in cams.items():
                n = cfg.size_of(key)
                values[key] = (
                    self.render_camera(camera, n, n) if on else np.zeros((n, n, 3), np.uint8)
                )
            return {
                "exterior_image": values.pop("exterior_image"),
                "wrist_image": values.pop("wrist_image"),
                **values,
            }
        images = {}
        for key, (camera, on) in cams.items():
            n = cfg.size_of(key)
            if on:
                images[key] = lambda camera=camera, n=n: self.render_camera(camera, n, n)
            else:
                values[key] = np.zeros((n, n, 3), np.uint8)
        generation = self._generation
        return LazyObservation(values, images, lambda: generation == self._generation)

    def _info(self, grip_event, started, ended, reason) -> dict[str, Any]:
        return {
            "success": dict(self._success),
            "partial_success": subtasks.partial_success(self._success),
            "gripper_event": grip_event,
            "finger_contacts": self._contacts,
            "contact_started": tuple(started),
            "contact_ended": tuple(ended),
            "drawer_opening": float(self.data.qpos[self._drawer_qadr]),
            "sim_time": self._steps * self.control_dt,
            "termination_reason": reason,
        }

    def render(self):
        if self.render_mode == "rgb_array":
            return self.render_camera(scene.EXTERIOR_CAMERA)
        return None

    def close(self) -> None:
        for r in (self._renderer, self._big_renderer, *self._sized.values()):
            if r is not None:
                r.close()
        self._renderer = self._big_renderer = None
        self._sized = {}
