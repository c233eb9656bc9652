"""Rung (d): the paper's regime as a labelled CONTROL prior (``--policy paper_regime``).

NOT A VLA, and not a learned model: a prior that *reaches* well from wherever the arm is and
*fails at contact*, as the paper assumes of pi0.5. It reads PRIVILEGED simulator state
(``object_poses``, the joints, the gripper) and the nominal table of the experiments' scenes, so
it runs only in the simulated cell. Stateless: each plan rolls the scripted expert's servo
(:class:`assistron.sim.expert.DiffIK`) out for the chunk's 15 steps on a kinematic copy of the
scene, closing the gripper ``grasp_error_m`` above the grasp point and releasing
``release_error_m`` short of the receptacle, and returns it as the mean of a Gaussian action
prior of std ``spread`` (rad/s; the gripper's a tenth), which every blender fuses unchanged; the
person's weight is :func:`user_weight`. Spec: ``paper_regime`` or
``paper_regime:spread=0.1,grasp_error=0.03,release_error=0.1``. Why: ``docs/decisions.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.core.interfaces import ActionLayout
from assistron.core.measurement import AffineNormalizer
from assistron.errors import ConfigError
from assistron.policies.base import FlowChunkPolicy
from assistron.policies.registry import register_backend
from assistron.sim.tasks import DRAWER_OPEN_M as DRAWER_OPEN_ENOUGH_M
from assistron.sim.tasks import DRAWER_PULL_M
from assistron.util.options import parse_options

JOINT_HALF_RANGE = 0.5
"""rad/s: the prior's normalized action space is ``qd / 0.5`` (gripper ``2 g - 1``), about the
range of the learned priors, so ``Sigma_u = 0.005`` is 0.141 normalized here as there."""


@dataclass(frozen=True)
class PaperRegimeConfig:
    """The control's knobs (all stated in every result that uses it).

    ``spread``: standard deviation of the Gaussian action prior around the expert-like chunk,
    rad/s per joint and step (the gripper's is ``spread / 10``). ``smoothness``: the share of
    that variance that is one velocity offset over the whole chunk (the correlation of any two
    steps), so a sample is a smooth chunk, not jitter. ``grasp_error_m``: the
    gripper closes this far above the grasp point (the drawer handle too). ``release_error_m``:
    the release point lies this far short of the receptacle, toward the robot.
    ``contact_spread``: the spread of a chunk that comes near contact (a descent, a grasp, a
    pull, lowering or releasing), None: ``spread`` (confidently wrong at contact; a larger value:
    uncertain at contact). ``carry_z``, ``hover_m``: the expert's transport and approach heights.
    """

    spread: float = 0.03
    contact_spread: float | None = None
    smoothness: float = 0.95
    grasp_error_m: float = 0.03
    release_error_m: float = 0.10
    hover_m: float = 0.12
    carry_z: float = 0.22

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "contact_spread":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"paper_regime {f.name} must be a finite number >= 0; got {v!r}")
        if self.spread <= 0:
            raise ConfigError("paper_regime spread must be > 0 rad/s (e.g. spread=0.1)")
        if self.smoothness > 1:
            raise ConfigError("paper_regime smoothness is a share of the variance: 0..1")

    @classmethod
    def parse(cls, target: str | None) -> PaperRegimeConfig:
        """``"spread=0.1,grasp_error=0.03"`` (names with or without ``_m``); None: defaults."""
        if not target:
            return cls()
        names = {f.name: f.name for f in fields(cls)}
        names.update({n[:-2]: n for n in list(names) if n.endswith("_m")})
        raw: dict[str, str] = {}
        for item in target.split(","):
            key, sep, val = item.partition("=")
            if not sep:
                raise ConfigError(
                    f"paper_regime option {item!r}: write KEY=VALUE with KEY one of "
                    f"{', '.join(sorted(names))} (e.g. paper_regime:spread=0.1)"
                )
            raw[names.get(key.strip(), key.strip())] = val
        return parse_options(cls, raw, "paper_regime option")


def user_weight(spread: float, sigma_u_var: float) -> float:
    """The person's weight in an exact Gaussian posterior: ``spread^2 / (spread^2 + Sigma_u)``."""
    return spread**2 / (spread**2 + sigma_u_var)


def gaussian_velocity(
    mean: Tensor, std: Tensor, rho: float = 0.0
) -> Callable[[Tensor, float], Tensor]:
    """Exact flow-matching velocity (paper convention, ``a_t = t a1 + (1-t) eps``) of the data
    distribution ``a1 ~ N(mean, Sigma)`` over chunks (H, D): per dim ``d`` the covariance over
    the H steps is ``std_d^2 (rho 1 1^T + (1 - rho) I)`` (each step's variance ``std_d^2``; two
    steps correlate by ``rho``). In the covariance's eigenbasis (the chunk's mean over time,
    the rest) ``v = mean + k_i(t) (a_t - t mean)_i`` with
    ``k(t) = (t l - (1 - t)) / (t^2 l + (1 - t)^2)`` for eigenvalue ``l``; ``std = 0`` gives
    ``-a_t / (1 - t)``."""

    def velocity(a_t: Tensor, t: float) -> Tensor:
        s2 = (std * std).to(a_t)
        m = mean.to(a_t)
        h = a_t.shape[-2]
        x = a_t - t * m
        along = x.mean(dim=-2, keepdim=True)  # the component along the all-ones direction
        lam_1, lam_r = s2 * (rho * h + 1.0 - rho), s2 * (1.0 - rho)

        def k(lam: Tensor) -> Tensor:
            return (t * lam - (1.0 - t)) / (t * t * lam + (1.0 - t) ** 2)

        return m + k(lam_1) * along + k(lam_r) * (x - along)

    return velocity


class _Shadow:
    """A kinematic copy of the nominal scene, set from an observation (for the servo);
    ``model``: share one already built (shadows only read it)."""

    def __init__(self, model: Any = None) -> None:
        import mujoco

        from assistron.sim import scene
        from assistron.sim.objects import DISTRACTOR, DRAWER_JOINT, OBJECT, object_names

        self.model = scene.build_model(scene.SceneConfig()) if model is None else model
        self.data = mujoco.MjData(self.model)
        self.config = type("Cfg", (), {"scene": scene.SceneConfig()})()
        m = self.model
        self.arm = np.array([m.jnt_qposadr[m.joint(j).id] for j in scene.ARM_JOINTS])
        self.fingers = np.array([m.jnt_qposadr[m.joint(j).id] for j in scene.FINGER_JOINTS])
        self.free = {
            n: int(m.jnt_qposadr[m.joint(f"{n}_free").id]) for n in object_names(OBJECT, DISTRACTOR)
        }
        self.drawer = int(m.jnt_qposadr[m.joint(DRAWER_JOINT).id])
        ids = [m.joint(j).id for j in scene.ARM_JOINTS]
        self.q_low, self.q_high = m.jnt_range[ids, 0].copy(), m.jnt_range[ids, 1].copy()
        self.site = m.site(scene.TCP_SITE).id
        self.handle = m.site("handle").id
        for n in object_names(DISTRACTOR):  # parked under the table, as in the default scenes
            self.data.qpos[self.free[n] : self.free[n] + 3] = (0.0, 0.0, -1.0)
        self._h0, self._axis = self._handle_axis()

    def _handle_axis(self) -> tuple[np.ndarray, np.ndarray]:
        import mujoco

        d = self.data
        d.qpos[self.drawer] = 0.0
        mujoco.mj_kinematics(self.model, d)
        h0 = d.site_xpos[self.handle].copy()
        d.qpos[self.drawer] = 0.1
        mujoco.mj_kinematics(self.model, d)
        axis = (d.site_xpos[self.handle] - h0) / 0.1
        return h0, axis / np.linalg.norm(axis)

    def sync(self, obs: Mapping[str, Any]) -> None:

        from assistron.sim import scene
        from assistron.sim.objects import OBJECT, object_names

        d = self.data
        d.qpos[self.arm] = np.asarray(obs["joint_position"], float).reshape(7)
        g = float(np.asarray(obs["gripper_position"]).reshape(-1)[0])
        d.qpos[self.fingers] = scene.FINGER_TRAVEL * (1.0 - g)
        poses = np.asarray(obs["object_poses"], float)
        for k, name in enumerate(object_names(OBJECT)):
            a = self.free[name]
            d.qpos[a : a + 3] = poses[k, :3]
            q = poses[k, 3:]
            d.qpos[a + 3 : a + 7] = q / max(np.linalg.norm(q), 1e-9)
        d.qpos[self.drawer] = float((poses[-1, :3] - self._h0) @ self._axis)
        self.forward()

    def forward(self) -> None:
        """Positions and what the Jacobians need (kinematics + com positions)."""
        import mujoco

        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def tcp(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()


class PaperRegimePrior(FlowChunkPolicy):
    """The paper-regime CONTROL prior (see the module docstring). Not a VLA."""

    privileged = True
    """Reads the simulator's object poses (``observation["object_poses"]``)."""

    label = "paper-regime control (privileged, scripted reaching, contact failures; not a VLA)"

    def __init__(self, config: PaperRegimeConfig | None = None) -> None:
        from assistron.sim.expert import ExpertConfig

        self.config = config or PaperRegimeConfig()
        self.layout = ActionLayout()
        n = self.layout.executed_dims
        half = torch.full((n,), JOINT_HALF_RANGE, dtype=torch.float64)
        off = torch.zeros(n, dtype=torch.float64)
        half[7], off[7] = 0.5, 0.5
        self.measurement_normalizer = AffineNormalizer(off, half)
        self.expert_config = ExpertConfig()
        self._shadow: _Shadow | None = None
        self._expert: Any = None
        self.last_contact = False  # whether the last planned chunk came near contact
        self._std = self._std_for(self.config.spread)
        contact = self.config.contact_spread
        self._contact_std = self._std if contact is None else self._std_for(contact)
        self.metadata = {"control": "paper_regime", **asdict(self.config)}

    def _std_for(self, spread: float) -> Tensor:
        std = torch.zeros(self.layout.action_dim)
        std[:7] = spread / JOINT_HALF_RANGE
        std[7] = 0.1 * spread / 0.5
        return std

    # ------------------------------------------------------------------ the flow prior
    def encode(
        self, observation: Mapping[str, Any], prompt: str | None = None
    ) -> tuple[Tensor, Tensor]:
        """The mean chunk (H, 32) in normalized units for this observation and prompt, and the
        spread of this chunk (per dim: ``contact_spread`` when it comes near contact)."""
        self._check_observation(observation)
        actions = self.mean_chunk(observation, prompt or "")
        lay = self.layout
        norm = self.measurement_normalizer.normalize(torch.as_tensor(actions, dtype=torch.float64))
        out = torch.zeros(lay.horizon, lay.action_dim)
        out[:, : lay.executed_dims] = norm.float()
        return out, (self._contact_std if self.last_contact else self._std)

    @staticmethod
    def _check_observation(observation: Mapping[str, Any]) -> None:
        missing = [k for k in PaperRegimePrior.observation_keys if k not in observation]
        if missing:
            raise ValueError(
                f"observation lacks {missing}: the paper-regime control reads the simulator's "
                "object poses; it runs only in the simulated cell (assistron.sim)"
            )

    def velocity_fn(self, features: tuple[Tensor, Tensor]) -> Callable[[Tensor, float], Tensor]:
        mean, std = features
        return gaussian_velocity(mean, std, self.config.smoothness)

    def sample_noise(self, batch: int | None = None, generator: torch.Generator | None = None):
        shape = (self.layout.horizon, self.layout.action_dim)
        return torch.randn(shape if batch is None else (batch, *shape), generator=generator)

    def unnormalize(self, chunk: Tensor) -> Tensor:
        n = self.layout.executed_dims
        half = torch.full((n,), JOINT_HALF_RANGE)
        off = torch.zeros(n)
        half[7], off[7] = 0.5, 0.5
        return chunk[..., :n].float() * half.to(chunk.device) + off.to(chunk.device)

    # ---------------------------------------------------------------- the planner
    def _ensure(self) -> None:
        if self._shadow is None:
            from assistron.sim.expert import Expert

            self._shadow = _Shadow()
            self._expert = Expert(self._shadow, self.expert_config)

    def mean_chunk(self, observation: Mapping[str, Any], prompt: str) -> np.ndarray:
        """The expert-like chunk (H, 8) in robot units (rad/s, gripper 0..1)."""
        self._ensure()
        sh, ex = self._shadow, self._expert
        sh.sync(observation)
        subtask = subtask_for_prompt(prompt)
        g_meas = float(np.asarray(observation["gripper_position"]).reshape(-1)[0])
        plan = self._plan(subtask, g_meas)
        out = np.zeros((self.layout.horizon, 8))
        dt = 1.0 / self.layout.fps
        self.last_contact = False
        for k in range(self.layout.horizon):
            target, rot, speed, grip = plan.step(sh)
            self.last_contact |= plan.phase in CONTACT_PHASES
            if target is None:
                dq = np.zeros(7)
            else:
                dq, _, _ = ex.ik.velocity(target, rot, speed)
            out[k, :7], out[k, 7] = dq, grip
            plan.advance(sh, dq, dt)
        return out

    def _plan(self, subtask: str | None, g_meas: float) -> _Plan:
        return _Plan(self, subtask, g_meas, self._shadow, self._expert)

    # ------------------------------------------------------------------ batches
    observation_keys = ("joint_position", "gripper_position", "object_poses")
    """What :meth:`encode` reads (no camera: nothing is rendered for it)."""

    def encode_batch(self, observations: Any, prompts: list[str]) -> tuple[Tensor, Tensor]:
        """:meth:`encode` of several observations, the servo rolled out for all of them at once
        (:func:`assistron.policies.servo_batch.mean_chunks`): means (B, H, 32), spreads
        (B, 1, 32)."""
        from assistron.policies.servo_batch import mean_chunks

        for obs in observations:
            self._check_observation(obs)
        actions, contact = mean_chunks(self, observations, prompts)
        lay = self.layout
        norm = self.measurement_normalizer.normalize(torch.as_tensor(actions, dtype=torch.float64))
        out = torch.zeros(len(observations), lay.horizon, lay.action_dim)
        out[..., : lay.executed_dims] = norm.float()
        stds = [self._contact_std if c else self._std for c in contact]
        return out, torch.stack(stds)[:, None]

    def contact_targets(
        self, observation: Mapping[str, Any], prompt: str
    ) -> tuple[str, np.ndarray, np.ndarray] | None:
        """Where this control makes contact from ``observation`` and where it should: ``(kind,
        wrong, right)``, kind ``grasp`` (the gripper closes ``grasp_error_m`` above the grasp
        point) or ``release`` (``release_error_m`` short of the receptacle); None when the
        sub-task has no such contact now (done, or pulling the drawer)."""
        self._ensure()
        self._shadow.sync(observation)
        g_meas = float(np.asarray(observation["gripper_position"]).reshape(-1)[0])
        plan = self._plan(subtask_for_prompt(prompt), g_meas)
        if plan.done or (plan.mode == "drawer" and plan.holding):
            return None
        if not plan.holding:
            wrong = plan.grasp + np.array([0.0, 0.0, self.config.grasp_error_m])
            return "grasp", wrong, plan.grasp.copy()
        wrong = np.array([*plan.target_xy, plan.release_z])
        return "release", wrong, wrong + np.array([self.config.release_error_m, 0.0, 0.0])


def subtask_for_prompt(prompt: str) -> str | None:
    """The sub-task a prompt asks for: an exact known phrase, else the object it names."""
    from assistron.sim import subtasks as sim_subtasks

    text = prompt.strip().lower()
    for name in sim_subtasks.subtask_names():
        spec = sim_subtasks.get_subtask(name)
        if text in (spec.prompt, *spec.user_phrases, *spec.train_phrases):
            return name
    keywords = (
        ("grape", "grape_in_drawer"),
        ("avocado", "avocado_in_box"),
        ("marker", "marker_in_red_cup"),
        ("pen", "marker_in_red_cup"),
        ("toothpaste", "toothpaste_in_blue_cup"),
        ("drawer", "open_drawer"),
    )
    for word, name in keywords:
        if word in text:
            return name
    return None


_OBJECT = {
    "grape_in_drawer": "grape",
    "avocado_in_box": "avocado",
    "marker_in_red_cup": "marker",
    "toothpaste_in_blue_cup": "toothpaste",
}
_RECEPTACLE = {
    "avocado_in_box": "box",
    "marker_in_red_cup": "red_cup",
    "toothpaste_in_blue_cup": "blue_cup",
}
_RELEASE_Z = {
    "grape_in_drawer": 0.09,
    "avocado_in_box": 0.12,
    "marker_in_red_cup": 0.2,
    "toothpaste_in_blue_cup": 0.2,
}
DRAWER_TARGET_M = DRAWER_PULL_M
"""Opening the drawer is pulled to (the expert's, ``sim.tasks.DRAWER_PULL_M``)."""
CONTACT_PHASES = frozenset({"descend", "grasp", "pull", "lower", "release"})
"""The control's phases near contact (``contact_spread`` applies to a chunk that has one)."""
DRAWER_OPEN_M = DRAWER_OPEN_ENOUGH_M
"""Below this opening the grape waits for the drawer: the one "open enough" of
``sim.tasks.DRAWER_OPEN_M`` (the success threshold, by which the scripted expert and the
simulated person judge it too)."""


class _Plan:
    """One chunk's phase logic: which target the servo goes to, step by step, on the shadow
    ``sh`` with the expert ``ex`` that servos it."""

    def __init__(
        self, prior: PaperRegimePrior, subtask: str | None, g_meas: float, sh: _Shadow, ex: Any
    ) -> None:
        from assistron.core.kinematics import top_down
        from assistron.sim import subtasks as sim_subtasks
        from assistron.sim import tasks

        self.prior, self.cfg, self.ex, self.sh = prior, prior.config, ex, sh
        m, d = sh.model, sh.data
        self.subtask, self.carried, self.done = subtask, None, True
        self.phase = "done"
        self.grip = 0.0
        self._rot_now = d.site_xmat[sh.site].reshape(3, 3).copy()
        self.rot = self._rot_now
        if subtask is None or sim_subtasks.is_done(subtask, m, d):
            return
        self.done = False
        tcp = sh.tcp()
        drawer_needed = subtask == "open_drawer" or (
            subtask == "grape_in_drawer" and tasks.drawer_opening(m, d) < DRAWER_OPEN_M
        )
        self.mode = "drawer" if drawer_needed else "pick"
        if self.mode == "drawer":
            handle = d.site_xpos[sh.handle].copy()
            self.holding = g_meas > 0.2 and float(np.linalg.norm(tcp - handle)) < 0.04
            self.rot = top_down(0.0)
            self.grasp = handle + np.array([0.0, 0.0, 0.005])
            self.pull_to = DRAWER_TARGET_M
            return
        name = _OBJECT[subtask]
        pos = d.xpos[m.body(name).id].copy()
        reach = 0.07 if name in ("marker", "toothpaste") else 0.05
        self.holding = g_meas > 0.05 and float(np.linalg.norm(pos - tcp)) < reach
        if self.holding:
            self.carried = (name, pos - tcp)
            self.grip = 1.0
            self.target_xy = self._release_xy(subtask)
            self.release_z = _RELEASE_Z[subtask]
            return
        self.rot = top_down(self._grasp_yaw(name))
        g = pos.copy()
        g[2] = max(g[2], self.ex.cfg.grasp_z_min)
        self.grasp = g

    def _grasp_yaw(self, name: str) -> float:
        from assistron.core.kinematics import wrap_half_turn, yaw_of_quat

        sh = self.sh
        quat = sh.data.xquat[sh.model.body(name).id]
        if name == "grape":
            yaw = math.pi / 2
        elif name == "avocado":
            yaw = wrap_half_turn(yaw_of_quat(quat))
        else:  # long objects: close across the long axis
            yaw = yaw_of_quat(quat) + math.pi / 2
        return self.ex.best_yaw(yaw)

    def _release_xy(self, subtask: str) -> np.ndarray:
        from assistron.sim.objects import CAB_DEPTH, DRAWER_WALL

        sh = self.sh
        m, d = sh.model, sh.data
        if subtask == "grape_in_drawer":
            front = d.xpos[m.body("drawer").id]
            cab = d.xpos[m.body("cabinet").id]
            middle = front[0] + DRAWER_WALL + cab[0] - CAB_DEPTH / 2
            xy = np.array([0.5 * middle, cab[1]])
        else:
            xy = d.xpos[m.body(_RECEPTACLE[subtask]).id][:2].copy()
        return xy - np.array([self.cfg.release_error_m, 0.0])

    def step(self, sh: _Shadow):
        """(target position or None, orientation, speed, gripper) for this step."""
        from assistron.sim import tasks

        c, ec = self.cfg, self.ex.cfg
        tcp = sh.tcp()
        if self.done:
            self.phase = "done"
            return None, self.rot, ec.max_speed, 0.0
        if self.mode == "drawer":
            if not self.holding:
                return self._reach(tcp, self.grasp)
            opening = tasks.drawer_opening(sh.model, sh.data)
            if opening >= self.pull_to - 0.01:
                self.phase = "release"  # the person's contact
                return None, self.rot, ec.slow_speed, 0.0
            h = sh.data.site_xpos[sh.handle]
            goal = h + sh._axis * (self.pull_to - opening)
            self.phase = "pull"
            return goal, self.rot, 0.1, 1.0
        if not self.holding:
            return self._reach(tcp, self.grasp)
        target = np.array([*self.target_xy, c.carry_z])
        side = float(np.linalg.norm(tcp[:2] - self.target_xy))
        if side > 0.03 and tcp[2] < c.carry_z - 0.03:
            self.phase = "lift"
            return np.array([tcp[0], tcp[1], c.carry_z]), self.rot, 0.15, 1.0
        if side > 0.01:
            self.phase = "transport"
            return target, self.rot, ec.max_speed, 1.0
        low = np.array([*self.target_xy, self.release_z])
        if tcp[2] > self.release_z + 0.01:
            self.phase = "lower"
            return low, self.rot, ec.slow_speed, 1.0
        self.phase = "release"  # in the wrong place
        return None, self.rot, ec.slow_speed, 0.0

    def _reach(self, tcp: np.ndarray, grasp: np.ndarray):
        """Up first when low and elsewhere (the expert's retreat: no dragging through the drawer),
        approach the hover point, descend, close ``grasp_error_m`` too high."""
        c, ec = self.cfg, self.ex.cfg
        close_at = grasp + np.array([0.0, 0.0, c.grasp_error_m])
        hover = grasp + np.array([0.0, 0.0, c.hover_m])
        side = float(np.linalg.norm(tcp[:2] - grasp[:2]))
        if side > 0.04 and tcp[2] < hover[2] - 0.03:  # low and elsewhere: straight up first,
            up = np.array([tcp[0], tcp[1], hover[2]])  # turning the hand only once clear
            self.phase = "up"
            return up, self._rot_now, ec.max_speed, 0.0
        if side > 0.02 or tcp[2] > hover[2] + 0.03:
            self.phase = "approach"
            return hover, self.rot, ec.max_speed, 0.0
        if float(np.linalg.norm(tcp - close_at)) > 0.008:
            self.phase = "descend"
            return close_at, self.rot, ec.slow_speed, 0.0
        self.phase = "grasp"  # too early: the fingers close over the object
        return close_at, self.rot, ec.slow_speed, 1.0

    def advance(self, sh: _Shadow, dq: np.ndarray, dt: float) -> None:
        """Integrate the joints one step (kinematics), carrying a held object along."""
        import mujoco

        d = sh.data
        q = d.qpos[sh.arm] + dq * dt
        d.qpos[sh.arm] = np.clip(q, sh.q_low, sh.q_high)
        mujoco.mj_kinematics(sh.model, d)
        if self.carried is not None:
            name, rel = self.carried
            a = sh.free[name]
            d.qpos[a : a + 3] = sh.tcp() + rel
        sh.forward()


@register_backend("paper_regime")
def load_backend(target: str | None = None, **options: Any) -> PaperRegimePrior:
    """``paper_regime[:KEY=VALUE,...]``: the paper-regime CONTROL prior (not a VLA)."""
    if options:
        raise ConfigError(f"paper_regime takes its options in the spec, not {sorted(options)}")
    return PaperRegimePrior(PaperRegimeConfig.parse(target))
