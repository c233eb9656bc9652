"""Scripted expert: solves each sub-task from privileged object poses.

Joint velocities come from damped-least-squares differential IK on MuJoCo's Jacobian at the
``tcp`` site (6-D pose servo + null-space pull toward the home posture), emitted in the
environment's action layout (7 joint velocities + gripper target, DROID convention).

Usage (the generator reads the env state each time it is advanced, so step the env in between)::

    for step in solve(env, "open_drawer"):
        obs, reward, terminated, truncated, info = env.step(step.action)

Every :class:`ExpertStep` carries its ``phase`` (approach, descend, grasp, lift, transport,
insert, release, retreat, pull) and ``interaction`` (True in contact-rich phases), useful as labels
for the interaction detector (paper Sec. 3).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from assistron.core.kinematics import (
    dls,
    joint_dofs,
    nullspace,
    rotation_error,
    site_jacobian,
    top_down,
    up_by,
)
from assistron.sim import objects, scene
from assistron.sim.subtasks import get_subtask, subtask_names

INTERACTION_PHASES = frozenset({"descend", "grasp", "insert", "release", "pull"})


@dataclass(frozen=True)
class ExpertConfig:
    """Gains and limits of the scripted expert."""

    max_speed: float = 0.25  # m/s, TCP linear speed cap
    slow_speed: float = 0.08  # m/s near contact
    max_rot_speed: float = 1.2  # rad/s
    pos_gain: float = 4.0  # 1/s
    rot_gain: float = 3.0  # 1/s
    damping: float = 0.05  # DLS damping lambda
    null_gain: float = 0.5
    pos_tol: float = 0.006
    rot_tol: float = 0.06
    hover: float = 0.12  # approach height above the grasp point
    carry_z: float = 0.22  # transport height of the TCP
    grasp_z_min: float = 0.034  # lowest TCP height (fingertips just above the table)
    grip_steps: int = 10  # control steps to close / open the gripper
    phase_timeout: int = 120  # control steps before a motion phase gives up
    upright_pitch: float = 0.95  # rad (54 deg): tilt of long objects before insertion
    insert_clearance: float = 0.035  # height of a long object's lower end above the cup floor
    limit_margin: float = 0.25  # rad: joints closer than this to a limit are pushed away


class ObjectAbsent(Exception):
    """The sub-task's object is not on the table (domain randomization removed it)."""


@dataclass
class ExpertStep:
    """One control step of the expert."""

    action: np.ndarray  # (8,) joint velocities + gripper target
    subtask: str
    phase: str
    interaction: bool


class DiffIK:
    """Damped least-squares differential IK at the ``tcp`` site."""

    def __init__(self, env, cfg: ExpertConfig):
        self.env, self.cfg = env, cfg
        m = env.model
        self.site = m.site(scene.TCP_SITE).id
        self.dofs = joint_dofs(m, scene.ARM_JOINTS)
        self.qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in scene.ARM_JOINTS])
        self.posture = scene.HOME_QPOS.copy()  # null-space reference
        self._scratch = mujoco.MjData(m)

    def solve_pose(self, p_target: np.ndarray, r_target: np.ndarray, seed: np.ndarray):
        """Joint configuration reaching the pose within the joint limits (bounded least squares).

        Runs on a scratch ``MjData``; the env's state is untouched. Returns (q, residual).
        """
        from scipy.optimize import least_squares

        m, sd = self.env.model, self._scratch
        sd.qpos[:] = self.env.data.qpos
        lo = self.env.q_low + 0.5 * self.cfg.limit_margin
        hi = self.env.q_high - 0.5 * self.cfg.limit_margin

        def residual(q):
            sd.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, sd)
            r = sd.site_xmat[self.site].reshape(3, 3)
            return np.concatenate(
                [
                    sd.site_xpos[self.site] - p_target,
                    0.2 * rotation_error(r_target, r),
                    0.01 * (q - seed),
                ]
            )

        res = least_squares(residual, np.clip(seed, lo, hi), bounds=(lo, hi), max_nfev=200)
        return res.x, float(np.max(np.abs(res.fun[:6])))

    def jacobian(self) -> np.ndarray:
        """(6, 7) world-aligned TCP Jacobian at the env's current state."""
        return site_jacobian(self.env.model, self.env.data, self.site, self.dofs)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and orientation at arm configuration ``q`` (the env is untouched)."""
        m, sd = self.env.model, self._scratch
        sd.qpos[:] = self.env.data.qpos
        sd.qpos[self.qadr] = q
        mujoco.mj_kinematics(m, sd)
        return sd.site_xpos[self.site].copy(), sd.site_xmat[self.site].reshape(3, 3)

    def tcp(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.env.data
        return d.site_xpos[self.site].copy(), d.site_xmat[self.site].reshape(3, 3).copy()

    def velocity(self, p_target: np.ndarray, r_target: np.ndarray, speed: float) -> tuple:
        """Joint velocities toward the target pose; also returns (pos error, rot error)."""
        d, c = self.env.data, self.cfg
        p, r = self.tcp()
        ep = p_target - p
        er = rotation_error(r_target, r)
        v = c.pos_gain * ep
        nv = np.linalg.norm(v)
        if nv > speed:
            v *= speed / nv
        w = c.rot_gain * er
        nw = np.linalg.norm(w)
        if nw > c.max_rot_speed:
            w *= c.max_rot_speed / nw
        jac = self.jacobian()
        dq = dls(jac, np.concatenate([v, w]), c.damping**2)
        q = d.qpos[self.qadr]
        lo, hi = self.env.q_low + c.limit_margin, self.env.q_high - c.limit_margin
        push = np.where(q < lo, lo - q, 0.0) + np.where(q > hi, hi - q, 0.0)
        dq += nullspace(jac, c.null_gain * (self.posture - q) + 4.0 * push)
        scale = np.max(np.abs(dq) / (0.9 * scene.JOINT_VELOCITY_LIMITS))
        if scale > 1.0:
            dq /= scale
        return dq, float(np.linalg.norm(ep)), float(np.linalg.norm(er))


class Expert:
    """Phase machine shared by all sub-tasks."""

    def __init__(self, env, cfg: ExpertConfig | None = None):
        self.env = getattr(env, "unwrapped", env)  # gym.make wrappers: read the base env
        self.cfg = cfg or ExpertConfig()
        self.ik = DiffIK(self.env, self.cfg)
        self.gripper = 0.0
        self.grasp_yaw = 0.0
        self.focus: str | None = None
        """The body the routine works on now (set by :meth:`pick` and the drawer routine;
        None before either ran)."""
        self.last_ik_residual = 0.0
        """The largest residual of the joint-space way-points' IK so far
        (:func:`assistron.sim.routines.insert_upright`)."""

    # ------------------------------------------------------------------ primitives
    def move(
        self,
        subtask: str,
        phase: str,
        target,
        rot: np.ndarray,
        speed: float | None = None,
        tol: float | None = None,
        timeout: int | None = None,
    ) -> Iterator[ExpertStep]:
        """Servo the TCP to ``target`` (array or callable giving one), orientation ``rot``."""
        c = self.cfg
        speed = c.max_speed if speed is None else speed
        tol = c.pos_tol if tol is None else tol
        for _ in range(timeout or c.phase_timeout):
            p_t = target() if callable(target) else target
            dq, ep, er = self.ik.velocity(np.asarray(p_t, float), rot, speed)
            if ep < tol and er < c.rot_tol:
                return
            yield self._step(dq, subtask, phase)

    def until_passed(
        self, steps: Iterator[ExpertStep], target, rot: np.ndarray
    ) -> Iterator[ExpertStep]:
        """``steps`` of an approach to the way-point ``target`` until the hand is past it: above
        the target (within 4 cm sideways), lower than the way-point and roughly oriented (within
        3 ``rot_tol``). A person does not climb back to a hover point the hand already passed
        (the simulated users' intent), nor does the expert resumed from a person's state."""
        for step in steps:
            p, r = self.ik.tcp()
            goal = np.asarray(target() if callable(target) else target, float)
            side = float(np.linalg.norm(p[:2] - goal[:2]))
            err = float(np.linalg.norm(rotation_error(rot, r)))
            if side < 0.04 and p[2] < goal[2] and err < 3 * self.cfg.rot_tol:
                return
            yield step

    def move_joints(
        self,
        subtask: str,
        phase: str,
        q_goal: np.ndarray,
        speed: float = 0.8,
        tol: float = 0.02,
        timeout: int | None = None,
    ) -> Iterator[ExpertStep]:
        """Joint-space move (used for large re-orientations the Cartesian servo handles badly)."""
        for _ in range(timeout or self.cfg.phase_timeout):
            err = q_goal - self.env.data.qpos[self.ik.qadr]
            if np.max(np.abs(err)) < tol:
                return
            dq = 3.0 * err
            scale = np.max(np.abs(dq)) / speed
            if scale > 1.0:
                dq /= scale
            yield self._step(dq, subtask, phase)

    def hold_gripper_joint(self, subtask: str, phase: str, value: float, q: np.ndarray):
        """Hold joint configuration ``q`` while the gripper moves to ``value``."""
        self.gripper = value
        for _ in range(self.cfg.grip_steps):
            err = q - self.env.data.qpos[self.ik.qadr]
            yield self._step(3.0 * err, subtask, phase)

    def hold_gripper(self, subtask: str, phase: str, value: float, rot: np.ndarray):
        """Hold the TCP still while the gripper moves to ``value``."""
        p, _ = self.ik.tcp()
        self.gripper = value
        for _ in range(self.cfg.grip_steps):
            dq, _, _ = self.ik.velocity(p, rot, self.cfg.slow_speed)
            yield self._step(dq, subtask, phase)

    def _step(self, dq: np.ndarray, subtask: str, phase: str) -> ExpertStep:
        a = np.concatenate([dq, [self.gripper]]).astype(np.float32)
        return ExpertStep(a, subtask, phase, phase in INTERACTION_PHASES)

    def best_yaw(self, yaw: float) -> float:
        """Among the equivalent grasp yaws ``yaw + k*pi``, the one keeping joint 7 mid-range.

        For a top-down TCP a world-z rotation by ``d`` is a joint-7 rotation by ``-d``.
        """
        _, r = self.ik.tcp()
        current = math.atan2(r[1, 0], r[0, 0])
        q7 = float(self.env.data.qpos[self.ik.qadr][6])
        best = None
        for k in (-2, -1, 0, 1, 2):
            cand = yaw + k * math.pi
            d = (cand - current + math.pi) % (2 * math.pi) - math.pi
            score = abs(q7 - d)
            if best is None or score < best[0]:
                best = (score, current + d)
        return best[1]

    def clearest_yaw(
        self, name: str, candidates: tuple[float, ...], good_enough: float = 0.02
    ) -> float:
        """First grasp yaw (in preference order) whose fingertips clear the other objects by
        ``good_enough`` metres; else the one with the most clearance."""
        pos, _ = self.pose(name)
        others = []
        for other in objects.of_kind(objects.OBJECT, objects.DISTRACTOR):
            p, _ = self.pose(other.name)
            if other.name != name and p[2] > -0.1 and p[2] < 0.15:  # on the table, not in a cup
                others.append((p[:2], other.footprint))
        best = None
        for yaw in candidates:
            closing = top_down(yaw)[:, 1][:2]
            tips = (pos[:2] + 0.055 * closing, pos[:2] - 0.055 * closing)
            clear = min((np.linalg.norm(t - p) - r for t in tips for p, r in others), default=1.0)
            if clear >= good_enough:
                return yaw
            if best is None or clear > best[0] + 1e-3:
                best = (clear, yaw)
        return best[1]

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.env.model, self.env.data
        bid = m.body(name).id
        return d.xpos[bid].copy(), d.xquat[bid].copy()

    def pick(self, subtask: str, name: str, yaw: float, offset: np.ndarray | None = None):
        """Approach, descend, grasp and lift ``name`` with a top-down grasp of angle ``yaw``."""
        c = self.cfg
        self.focus = name
        yaw = self.best_yaw(yaw)
        self.grasp_yaw = yaw
        rot = top_down(yaw)
        pos, _ = self.pose(name)
        if pos[2] < -0.1:  # absent from this scene (parked off the table): nothing to do
            raise ObjectAbsent(name)
        g = pos + (np.zeros(3) if offset is None else offset)
        g[2] = max(g[2], c.grasp_z_min)
        self.gripper = 0.0
        yield from self.move(subtask, "approach", g + up_by(c.hover), rot)
        yield from self.move(subtask, "descend", g, rot, speed=c.slow_speed, tol=0.004)
        yield from self.hold_gripper(subtask, "grasp", 1.0, rot)
        yield from self.move(subtask, "lift", g + up_by(c.carry_z - g[2]), rot, speed=0.15)

    def place(self, subtask: str, target: np.ndarray, rot: np.ndarray, release_z: float):
        """Transport above ``target``, lower to ``release_z``, release and retreat upward
        (:meth:`carry_over`, then :meth:`lower_and_release`)."""
        yield from self.carry_over(subtask, target, rot)
        yield from self.lower_and_release(subtask, target, rot, release_z)

    def carry_over(self, subtask: str, target: np.ndarray, rot: np.ndarray):
        """Transport the held object to the carry height above ``target``."""
        above = np.array([target[0], target[1], self.cfg.carry_z])
        yield from self.move(subtask, "transport", above, rot, timeout=200)

    def lower_and_release(self, subtask: str, target: np.ndarray, rot: np.ndarray, release_z):
        """From above ``target``: lower to ``release_z``, release and retreat up to the carry
        height above ``target`` (a way-point of the task, not of where the hand happens to be)."""
        c = self.cfg
        yield from self.move(
            subtask, "insert", [target[0], target[1], release_z], rot, speed=c.slow_speed, tol=0.005
        )
        yield from self.hold_gripper(subtask, "release", 0.0, rot)
        yield from self.move(subtask, "retreat", [target[0], target[1], c.carry_z], rot)

    def home(self, subtask: str = "home"):
        """Return to a neutral pose above the table centre."""
        yield from self.move(subtask, "retreat", np.array([0.45, 0.0, 0.35]), top_down(0.0))


def solve(env, subtask: str, cfg: ExpertConfig | None = None) -> Iterator[ExpertStep]:
    """Expert actions for one sub-task from the env's current state (step the env in between)."""
    routine = get_subtask(subtask).routine  # unknown names raise ValueError listing the known
    try:
        yield from routine(Expert(env, cfg), subtask)
    except ObjectAbsent:
        return  # no actions: the predicate stays False, as it would for a person


def solve_all(
    env, subtasks: tuple[str, ...] | None = None, cfg: ExpertConfig | None = None
) -> Iterator[ExpertStep]:
    """The whole scene-recovery sequence (the paper's order), one sub-task after another."""
    names = subtask_names() if subtasks is None else tuple(subtasks)
    routines = [(name, get_subtask(name).routine) for name in names]
    expert = Expert(env, cfg)
    for name, routine in routines:
        try:
            yield from routine(expert, name)
        except ObjectAbsent:
            continue


@dataclass
class RolloutResult:
    """Outcome of running the expert in an env."""

    success: dict[str, bool]
    steps: int
    termination_reason: str | None
    phases: list[str]


def rollout(
    env,
    subtasks: tuple[str, ...],
    seed: int | None = None,
    cfg: ExpertConfig | None = None,
    settle_steps: int = 8,
) -> RolloutResult:
    """Reset with ``seed``, run the expert on ``subtasks`` and report the final predicates."""
    _, info = env.reset(seed=seed)
    phases: list[str] = []
    reason = None
    steps = 0
    done = False
    for step in solve_all(env, subtasks, cfg):
        _, _, term, trunc, info = env.step(step.action)
        phases.append(step.phase)
        steps += 1
        if term or trunc:
            reason, done = info["termination_reason"], True
            break
    if not done:
        hold = np.concatenate([np.zeros(7), [0.0]])
        for _ in range(settle_steps):
            _, _, term, trunc, info = env.step(hold)
            steps += 1
            if term or trunc:
                reason = info["termination_reason"]
                break
    return RolloutResult(dict(info["success"]), steps, reason, phases)


@dataclass(frozen=True)
class PerturbConfig:
    """Imperfections injected into expert demonstrations (near-miss data for the detector).

    ``action_noise``: std of Gaussian noise on the joint velocities (rad/s). ``hesitation_prob``:
    per-step chance, while approaching / descending / transporting, of holding still for
    ``hesitation_steps`` ticks. ``abort_prob``: per-episode chance of one aborted approach: in the
    descend phase the arm backs off along its last ``abort_steps`` moves, then the expert (which
    servos from the current state) approaches again. Aborts and hesitations carry
    ``interaction=False`` and no gripper change, so the frames near the object are negatives.
    """

    action_noise: float = 0.08
    hesitation_prob: float = 0.01
    hesitation_steps: tuple[int, int] = (5, 20)
    abort_prob: float = 0.5
    abort_steps: int = 12


def perturbed(
    steps: Iterator[ExpertStep], cfg: PerturbConfig, rng: np.random.Generator
) -> Iterator[ExpertStep]:
    """Wrap an expert step stream with noise, hesitations and one aborted approach."""
    history: deque[np.ndarray] = deque(maxlen=max(1, cfg.abort_steps))
    will_abort = rng.random() < cfg.abort_prob
    for step in steps:
        if step.phase in ("approach", "descend", "transport") and (
            rng.random() < cfg.hesitation_prob
        ):
            hold = np.concatenate([np.zeros(7), step.action[7:]]).astype(np.float32)
            for _ in range(int(rng.integers(*cfg.hesitation_steps))):
                yield ExpertStep(hold, step.subtask, "hesitate", False)
        if will_abort and step.phase == "descend" and len(history) == history.maxlen:
            will_abort = False
            for a in reversed(history):
                back = np.concatenate([-a[:7], a[7:]]).astype(np.float32)
                yield ExpertStep(back, step.subtask, "abort", False)
            history.clear()
        noisy = step.action.copy()
        noisy[:7] += rng.normal(0.0, cfg.action_noise, 7).astype(np.float32)
        history.append(noisy)
        yield ExpertStep(noisy, step.subtask, step.phase, step.interaction)
