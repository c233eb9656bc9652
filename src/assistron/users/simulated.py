"""Goal-directed simulated users that drive the same interfaces a person does.

A :class:`SimulatedUser` knows the goal scene (privileged object poses, as a person sees the
table and the goal image) and forms its *intent* with the scripted expert of
:mod:`assistron.sim.expert`: at every tick the twist the expert would command at the TCP
(``J(q) dq``) and the gripper it would want. What reaches the robot is what a person on a
gamepad could produce from that intent:

* reaction delay (the intent is read from a delay line), first-order lag of the stick, and
  heading noise (a slowly varying random rotation of the commanded direction);
* bandwidth: the twist is expressed as stick deflections through the Xbox map of
  :mod:`assistron.teleop.mapping` (left stick x/y, left bumper / trigger z; right stick
  roll/pitch, right bumper / trigger yaw), so speed caps, deadzones and binary bumpers apply;
  users who cannot work both sticks at once move translation *or* rotation, whichever error
  is larger;
* A / B presses when the intent's gripper changes, after the reaction delay;
* spoken prompts in the user's own words when a sub-task starts (hold X for ``speak_s``).

Active-control time is an outcome, not an input: under ``method="assistron"`` the user only
takes the stick when the robot goes wrong (moves away from the intent or stalls for longer than
its patience), or when the arbiter hands over (ASSIST); under ``"vla"`` it only speaks; under
``"direct"`` it drives all the time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np

from assistron.loop import UserInput
from assistron.teleop.mapping import DEFAULT_MAP, GamepadMap, axes_from_controls, twist_from_axes

HUMAN_GRASP_TOL = 0.012
"""Distance (m) to the grasp point at which a simulated user presses A."""

PUSH_RAMP_S = 3.0
"""Seconds of a robot not following before a simulated user pushes the stick fully."""

GRIP_PRESS_S = 0.7
"""How long a simulated user holds A / B (the gripper needs ~0.5 s to close)."""

PARAPHRASES: dict[str, tuple[str, ...]] = {
    "open_drawer": (
        "open the drawer",
        "please pull the drawer open",
        "can you open the drawer",
        "open up the drawer for me",
    ),
    "grape_in_drawer": (
        "put the grape in the drawer",
        "place the grape inside the drawer",
        "move the grape into the drawer",
        "drop the grape in the drawer please",
    ),
    "avocado_in_box": (
        "put the avocado in the box",
        "place the avocado into the box",
        "move the avocado to the box",
        "pick up the avocado and put it in the box",
    ),
    "marker_in_red_cup": (
        "put the marker pen in the red cup",
        "insert the marker into the red cup",
        "place the pen in the red cup",
        "put the marker in the red cup please",
    ),
    "toothpaste_in_blue_cup": (
        "put the toothpaste in the blue cup",
        "insert the toothpaste into the blue cup",
        "place the toothpaste tube in the blue cup",
        "put the toothpaste in the blue cup please",
    ),
}


@dataclass(frozen=True)
class UserProfile:
    """Parameters of one simulated person (expert .. impaired are points in this space)."""

    name: str = "novice"
    reaction_delay_s: float = 0.4
    lag_tau_s: float = 0.25
    heading_noise_deg: float = 15.0
    speed_fraction: float = 0.8  # of the gamepad's max speed the user dares to use
    both_sticks: bool = False  # can translate and rotate at the same time
    patience_s: float = 2.0  # how long a wrong or stalled robot is tolerated (Assistron)
    correct_s: float = 1.5  # how long an intervention lasts at least
    speak_s: float = 2.0  # push-to-talk hold per prompt
    prompt_style: int = 0  # which paraphrase the user tends to say
    gain: float = 1.0  # proportional gain on the intent (1 = follow the expert's twist)
    give_up_s: float = 120.0  # time spent on one sub-task before moving on to the next
    reprompt_s: float = 40.0  # voice-only: repeat the instruction after this long

    def __post_init__(self) -> None:
        for name in (
            "reaction_delay_s",
            "lag_tau_s",
            "heading_noise_deg",
            "patience_s",
            "correct_s",
            "speak_s",
        ):
            if getattr(self, name) < 0 or not math.isfinite(getattr(self, name)):
                raise ValueError(f"UserProfile.{name} must be finite and >= 0")
        if not 0.05 <= self.speed_fraction <= 1.0:
            raise ValueError("UserProfile.speed_fraction must lie in [0.05, 1]")


PROFILES: dict[str, UserProfile] = {
    "expert": UserProfile("expert", 0.25, 0.12, 5.0, 1.0, True, 1.0, 1.0, 1.5, 0, 1.0),
    "novice": UserProfile("novice", 0.45, 0.3, 15.0, 0.75, False, 2.0, 1.5, 2.0, 1, 1.0),
    "impaired": UserProfile("impaired", 0.9, 0.6, 30.0, 0.45, False, 3.0, 2.5, 3.0, 2, 0.8),
}


def profile(name: str) -> UserProfile:
    """A named profile; unknown names raise ValueError listing the known ones."""
    if name not in PROFILES:
        raise ValueError(f"unknown user profile {name!r}; choose from {', '.join(PROFILES)}")
    return PROFILES[name]


def population(n: int = 17, seed: int = 0) -> list[UserProfile]:
    """``n`` seeded users spread between the expert and impaired profiles (the paper had 17).

    Each user is an interpolation ``expert + s (impaired - expert)`` with skill ``s`` drawn
    uniformly, plus per-user jitter; ``both_sticks`` for the most skilled third.
    """
    if n < 1:
        raise ValueError("population size must be >= 1")
    rng = np.random.default_rng(seed)
    lo, hi = PROFILES["expert"], PROFILES["impaired"]
    users = []
    for i, s in enumerate(rng.uniform(0.0, 1.0, size=n)):

        def mix(a: float, b: float, s: float = s) -> float:
            return float((a + s * (b - a)) * rng.uniform(0.85, 1.15))

        users.append(
            UserProfile(
                name=f"user{i:02d}",
                reaction_delay_s=mix(lo.reaction_delay_s, hi.reaction_delay_s),
                lag_tau_s=mix(lo.lag_tau_s, hi.lag_tau_s),
                heading_noise_deg=mix(lo.heading_noise_deg, hi.heading_noise_deg),
                speed_fraction=min(1.0, mix(lo.speed_fraction, hi.speed_fraction)),
                both_sticks=bool(s < 1 / 3),
                patience_s=mix(lo.patience_s, hi.patience_s),
                correct_s=mix(lo.correct_s, hi.correct_s),
                speak_s=mix(lo.speak_s, hi.speak_s),
                prompt_style=int(rng.integers(0, 4)),
                gain=mix(lo.gain, hi.gain),
            )
        )
    return users


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / (np.linalg.norm(axis) + 1e-12)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _push_through(
    twist: np.ndarray, gmap: GamepadMap, user: UserProfile, stuck_s: float = 0.0
) -> np.ndarray:
    """A person pushes the stick harder when the robot does not follow it.

    ``stuck_s`` is how long the robot has moved at less than half the commanded speed (as
    under posterior blending, when a confident VLA prior resists the command). The wanted
    motion then gets a floor on its stick deflection that grows from nothing to full
    deflection over ``PUSH_RAMP_S``; a robot that follows (Direct joystick) gets none.
    """
    out = np.array(twist, dtype=float)
    level = min(1.0, stuck_s / PUSH_RAMP_S)
    if level <= 0.0:
        return out
    for part, top in ((slice(0, 3), gmap.max_linear_speed), (slice(3, 6), gmap.max_angular_speed)):
        n = float(np.linalg.norm(out[part]))
        floor = level * user.speed_fraction * top
        if 1e-6 < n < floor:
            out[part] *= floor / n
    return out


DESCEND_ALIGN_M = 0.015
"""Sideways error (m) above which a person stops going down near the grasp point."""

DESCEND_CLEARANCE_M = 0.04
"""Height above the grasp point (m) below which a person only descends when lined up."""


def _descend_like_a_person(expert: Any, step: Any, tcp: np.ndarray, goal: np.ndarray) -> Any:
    """Adjust one descent step as a person at a gamepad would.

    Within ``DESCEND_CLEARANCE_M`` above the grasp point, a sideways error above
    ``DESCEND_ALIGN_M`` stops the downward motion (and, lower than half the clearance, lifts
    the hand back up) while the sideways correction goes on; the scripted expert's straight-line
    descent instead lands the fingers on the handle or the cabinet top whenever heading noise
    has pushed the hand a few centimetres off, and then pushes into it for good.
    """
    side = float(np.linalg.norm(tcp[:2] - goal[:2]))
    height = float(tcp[2] - goal[2])
    if side <= DESCEND_ALIGN_M or height >= DESCEND_CLEARANCE_M:
        return step
    m, d = expert.env.model, expert.env.data
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, expert.ik.site)
    jac = np.vstack([jp[:, expert.ik.dofs], jr[:, expert.ik.dofs]])
    twist = jac @ np.asarray(step.action[:7], float)
    lift = 0.03 if height < DESCEND_CLEARANCE_M / 2 else 0.0
    twist[2] = max(twist[2], lift)
    # back to joint space through the same damped least squares the expert uses
    dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), twist)
    action = np.concatenate([dq, np.asarray(step.action[7:], float)]).astype(np.float32)
    return replace(step, action=action)


def _cartesian_expert(E: Any) -> type:
    """The scripted expert, thinking in TCP poses only (as a person on a gamepad does).

    The expert's joint-space moves (used for the upright insertions) become Cartesian moves to
    the same TCP pose: a gamepad user cannot pick one of the arm's redundant configurations,
    so waiting for a joint-space tolerance would never end.
    """

    class CartesianExpert(E.Expert):
        def _fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            m, sd = self.env.model, self.ik._scratch
            sd.qpos[:] = self.env.data.qpos
            sd.qpos[self.ik.qadr] = q
            mujoco.mj_kinematics(m, sd)
            return sd.site_xpos[self.ik.site].copy(), sd.site_xmat[self.ik.site].reshape(3, 3)

        def move(self, subtask, phase, target, rot, speed=None, tol=None, timeout=None):
            """A person does not climb back to a hover way-point the robot already passed:
            an approach is done once the TCP is above the target (within 4 cm sideways),
            lower than the way-point and roughly oriented. In a descent a person lines up
            above the grasp point before going the last centimetres down, and backs up when
            the fingers sit on something (see :func:`_descend_like_a_person`)."""
            if phase == "descend":  # "close enough to grasp" for a person, not 4 mm
                tol = max(tol or 0.0, HUMAN_GRASP_TOL)
            inner = super().move(subtask, phase, target, rot, speed, tol, timeout)
            if phase == "descend":
                for step in inner:
                    goal = np.asarray(target() if callable(target) else target, float)
                    p, _ = self.ik.tcp()
                    yield _descend_like_a_person(self, step, p, goal)
                return
            if phase != "approach":
                yield from inner
                return
            for step in inner:
                p, r = self.ik.tcp()
                goal = np.asarray(target() if callable(target) else target, float)
                side = float(np.linalg.norm(p[:2] - goal[:2]))
                err = float(np.linalg.norm(E._rot_err(rot, r)))
                if side < 0.04 and p[2] < goal[2] and err < 3 * self.cfg.rot_tol:
                    return
                yield step

        def move_joints(self, subtask, phase, q_goal, speed=0.8, tol=0.02, timeout=None):
            p, r = self._fk(np.asarray(q_goal, float))
            yield from self.move(subtask, phase, p, r.copy(), speed=0.12, tol=0.01)

        def hold_gripper_joint(self, subtask, phase, value, q):
            _, r = self._fk(np.asarray(q, float))
            yield from self.hold_gripper(subtask, phase, value, r.copy())

    return CartesianExpert


class SimulatedUser:
    """A person at the gamepad and microphone, simulated (see the module docstring).

    ``env``: the unwrapped :class:`~assistron.sim.env.SceneRecoveryEnv` (privileged state).
    ``hear``: optional ``text -> transcript`` (e.g. espeak-ng + Whisper); default: exact text.
    """

    def __init__(
        self,
        env: Any,
        user: UserProfile,
        method: str = "assistron",
        subtasks: tuple[str, ...] | None = None,
        seed: int = 0,
        gmap: GamepadMap = DEFAULT_MAP,
        hear: Callable[[str], str] | None = None,
        max_retries: int = 2,
        control_hz: float = 15.0,
    ) -> None:
        from assistron.sim import expert as E
        from assistron.sim import scene as S
        from assistron.sim import tasks as T

        if method not in ("assistron", "direct", "vla", "assist_only"):
            raise ValueError(
                f"unknown method {method!r}; choose assistron, direct, vla or assist_only"
            )
        self.env, self.user, self.method, self.gmap = env, user, method, gmap
        self.subtasks = tuple(subtasks or T.SUBTASKS)
        unknown = set(self.subtasks) - set(T.SUBTASKS)
        if unknown:
            raise ValueError(f"unknown sub-tasks {sorted(unknown)}; choose from {T.SUBTASKS}")
        self._E, self._T = E, T
        self.rng = np.random.default_rng(seed)
        self.hear = hear
        self.dt = 1.0 / control_hz
        self.max_retries = max_retries
        m = env.model
        self._site = m.site(S.TCP_SITE).id
        self._dofs = np.array([m.jnt_dofadr[m.joint(j).id] for j in S.ARM_JOINTS])
        self._jp, self._jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        delay = max(0, round(user.reaction_delay_s / self.dt))
        self._intent_line: deque = deque(maxlen=delay + 1)
        self._twist = np.zeros(6)
        self._heading = np.zeros(3)
        self._active_until = -1.0
        self._bad_since: float | None = None
        self._task_i = 0
        self._retries = 0
        self._speak_until = -1.0
        self._spoken_for = -1
        self._spoke_at = 0.0
        self._task_start: float | None = None
        self._pending_transcript: str | None = None
        self._last_grip_intent = 0.0
        self._press: tuple[float, str] | None = None
        self.active_steps = 0
        self.talk_steps = 0
        self.phase = "start"
        self._tap = [0.0, 0.0]
        self._in_handover = False
        self._drove_last = False
        self._stuck_s = 0.0
        self._last_cmd = np.zeros(6)
        self._skip_lost = False
        self._new_intent()

    # ----------------------------------------------------------------- intent
    @property
    def subtask(self) -> str | None:
        """The sub-task the user is working on (None when all are done)."""
        return self.subtasks[self._task_i] if self._task_i < len(self.subtasks) else None

    def _new_intent(self) -> None:
        # A person aims loosely at way-points (the contact phases keep their own tolerances)
        # and closes the loop more gently the slower they react: gain * (delay + lag) <= 0.8
        # keeps the delayed servo from oscillating around the target.
        u = self.user
        gain = min(4.0, 0.8 / max(u.reaction_delay_s + u.lag_tau_s, 1e-3))
        cfg = self._E.ExpertConfig(
            phase_timeout=100000, pos_tol=0.015, rot_tol=0.12, pos_gain=gain,
            rot_gain=min(3.0, gain),
        )  # fmt: skip
        self._expert = _cartesian_expert(self._E)(self.env, cfg)
        name = self.subtask
        self._gen = getattr(self._expert, name)() if name else None

    def _intent(self) -> tuple[np.ndarray, float, str]:
        """The expert's twist at the TCP, gripper and phase for this tick.

        When the expert's plan for the sub-task runs out without success (the robot or the
        user fumbled), the user starts the sub-task over; giving up is decided in :meth:`read`.
        """
        for _ in range(2):
            if self._gen is None:
                break
            try:
                step = next(self._gen)
            except StopIteration:
                self._retries += 1
                self._new_intent()
                continue
            except self._E.ObjectAbsent:
                # the object is off the table (knocked to the floor): a person gives this
                # sub-task up and goes on with the next one; it is not a device failure
                self._skip_lost = True
                self._gen = None
                break
            m, d = self.env.model, self.env.data
            mujoco.mj_jacSite(m, d, self._jp, self._jr, self._site)
            jac = np.vstack([self._jp[:, self._dofs], self._jr[:, self._dofs]])
            return jac @ np.asarray(step.action[:7], float), float(step.action[7]), step.phase
        return np.zeros(6), self._last_grip_intent, "done"

    def _next_subtask(self, now: float) -> None:
        self._task_i += 1
        self._retries = 0
        self._task_start = now
        self._new_intent()

    def _progress(self, now: float) -> None:
        """Move on when the sub-task is done, or give up on it (time budget, retries)."""
        name = self.subtask
        if name is None:
            return
        if self._T.PREDICATES[name](self.env.model, self.env.data):
            self._next_subtask(now)
            return
        if self._skip_lost:  # the sub-task's object fell off the table
            self._skip_lost = False
            self._next_subtask(now)
            return
        if self._task_start is None:
            self._task_start = now
        over_budget = now - self._task_start > self.user.give_up_s
        # a voice-only user cannot drive, so the expert's plan running out says nothing
        out_of_tries = self.method != "vla" and self._retries > self.max_retries
        if over_budget or out_of_tries:
            self._next_subtask(now)

    # ------------------------------------------------------------------ acting
    def _humanize(self, twist: np.ndarray) -> np.ndarray:
        u = self.user
        self._intent_line.append(twist)
        delayed = self._intent_line[0]
        # heading noise: a slowly varying rotation of the commanded directions
        sigma = math.radians(u.heading_noise_deg)
        self._heading = 0.95 * self._heading + 0.05 * self.rng.normal(0, sigma * 4.5, 3)
        ang = float(np.linalg.norm(self._heading))
        rot = _rotation(self._heading, ang) if ang > 1e-9 else np.eye(3)
        noisy = np.concatenate([rot @ delayed[:3], rot @ delayed[3:]]) * u.gain
        alpha = 1.0 if u.lag_tau_s == 0 else 1.0 - math.exp(-self.dt / u.lag_tau_s)
        self._twist = self._twist + alpha * (noisy - self._twist)
        return self._twist

    def _controls(self, twist: np.ndarray, grip: str | None, talk: bool) -> UserInput:
        g, u = self.gmap, self.user

        def deflection(x: np.ndarray, top: float) -> np.ndarray:
            d = x / top
            n = float(np.linalg.norm(d))
            return d * (u.speed_fraction / n) if n > u.speed_fraction else d

        v = deflection(twist[:3], g.max_linear_speed)
        w = deflection(twist[3:], g.max_angular_speed)
        if not u.both_sticks:  # one hand at a time: the larger relative error wins
            if np.linalg.norm(v) >= np.linalg.norm(w):
                w = np.zeros(3)
            else:
                v = np.zeros(3)
        pressed = []
        # bumpers are on/off at full speed: a person taps them (sigma-delta on the wanted speed)
        for i, (axis, button) in enumerate(((v, "lb"), (w, "rb"))):
            self._tap[i] += max(0.0, float(axis[2]))
            if self._tap[i] >= 0.5:
                self._tap[i] -= 1.0
                pressed.append(button)
            if axis[2] <= 0:
                self._tap[i] = 0.0
        if grip is not None:
            pressed.append(grip)
        if talk:
            pressed.append("x")

        def past_deadzone(x: float, y: float) -> tuple[float, float]:
            # the user pushes past the pad's (rescaled) radial deadzone, as people learn to
            n = math.hypot(x, y)
            if n < 1e-6:
                return 0.0, 0.0
            k = (g.deadzone + n * (1.0 - g.deadzone)) / n
            return x * k, y * k

        def trigger(x: float) -> float:
            return 0.0 if x <= 1e-6 else g.trigger_deadzone + x * (1.0 - g.trigger_deadzone)

        axes, buttons = axes_from_controls(
            left=past_deadzone(-v[1], v[0]),
            right=past_deadzone(w[0], w[1]),
            left_trigger=trigger(max(0.0, -v[2])),
            right_trigger=trigger(max(0.0, -w[2])),
            pressed=pressed,
            gmap=g,
        )
        out_twist, gripper, talk_held = twist_from_axes(axes, buttons, g)
        return UserInput(twist=out_twist, gripper=gripper, talk=talk_held)

    def _tcp_velocity(self) -> np.ndarray:
        """Linear velocity (m/s) of the TCP now, as a person sees the robot move."""
        m, d = self.env.model, self.env.data
        mujoco.mj_jacSite(m, d, self._jp, self._jr, self._site)
        return self._jp[:, self._dofs] @ d.qvel[self._dofs]

    def _update_stuck(self, robot_v: np.ndarray) -> None:
        """Accumulate time during which the robot moves at < half the user's commanded speed."""
        cmd = float(np.linalg.norm(self._last_cmd[:3]))
        moving = float(np.linalg.norm(robot_v))
        if cmd > 0.005 and moving < 0.5 * cmd:
            self._stuck_s += self.dt
        else:
            self._stuck_s = max(0.0, self._stuck_s - 2 * self.dt)

    def _robot_wrong(self, intent: np.ndarray, now: float, robot_v: np.ndarray) -> bool:
        """Has the robot moved away from the intent (or stalled) for longer than patience?"""
        want = intent[:3]
        speed = float(np.linalg.norm(want))
        if speed < 0.01:  # nothing to do in translation: judge orientation only by stalling
            bad = False
        else:
            cos = float(robot_v @ want) / (speed * (np.linalg.norm(robot_v) + 1e-9))
            bad = cos < 0.3 or np.linalg.norm(robot_v) < 0.2 * speed
        if not bad:
            self._bad_since = None
            return False
        if self._bad_since is None:
            self._bad_since = now
        return now - self._bad_since >= self.user.patience_s

    def read(
        self, observation: Mapping[str, Any], now: float, mode: str | None = None
    ) -> UserInput:
        """The user's input for this tick (the loop's :class:`UserInterface`)."""
        self._progress(now)
        name = self.subtask
        intent, grip_intent, self.phase = self._intent()
        robot_v = self._tcp_velocity()
        self._update_stuck(robot_v)
        twist = self._humanize(_push_through(intent, self.gmap, self.user, self._stuck_s))

        # --- voice: a new sub-task gets a spoken prompt (not for the joystick-only baseline)
        talk, transcript = False, None
        if self.method in ("assistron", "vla") and name is not None:
            stale = now - self._spoke_at > self.user.reprompt_s  # no progress: say it again
            if self._spoken_for != self._task_i or (stale and self.method == "vla"):
                self._spoken_for = self._task_i
                self._spoke_at = now
                self._speak_until = now + self.user.speak_s
                phrases = PARAPHRASES[name]
                text = phrases[self.user.prompt_style % len(phrases)]
                self._pending_transcript = self.hear(text) if self.hear else text
            if now < self._speak_until:
                talk = True
            elif self._pending_transcript is not None:
                transcript, self._pending_transcript = self._pending_transcript, None
        if talk:
            self.talk_steps += 1
            return self._controls(np.zeros(6), None, True)

        # --- gripper buttons: press after the reaction delay when the intent changes
        grip = None
        if grip_intent != self._last_grip_intent:
            self._last_grip_intent = grip_intent
            button = "a" if grip_intent > 0.5 else "b"
            self._press = (now + self.user.reaction_delay_s, button)
        if self._press is not None and now >= self._press[0]:
            # hold the button until the fingers have had time to move (a wide object stops
            # them early, so the measured opening is no signal of "done")
            if now < self._press[0] + GRIP_PRESS_S and self.method != "vla":
                grip = self._press[1]
            else:
                self._press = None
                self._in_handover = False  # the grasp / release the system asked for is done

        if self._press is not None:  # wait for the gripper before moving on (a person would)
            twist = np.zeros(6)

        # --- who drives
        if self.method == "vla":
            drive = False
        elif self.method in ("direct", "assist_only"):
            drive = True
        else:
            # A handover is the system switching to ASSIST while the user was idle; it lasts
            # until the user's grasp / release. (Driving keeps the mode in ASSIST by itself, so
            # "the mode is assist" alone is no reason to keep driving.)
            if mode != "assist":
                self._in_handover = False
            elif not self._drove_last:
                self._in_handover = True
            wrong = self._robot_wrong(intent, now, robot_v)
            if wrong:
                self._active_until = now + self.user.correct_s
            drive = self._in_handover or wrong or now < self._active_until or grip is not None
        self._drove_last = drive
        if not drive:
            self._last_cmd = np.zeros(6)
            return UserInput(transcript=transcript)
        out = self._controls(twist, grip, False)
        self._last_cmd = np.asarray(out.twist, dtype=float)
        if np.any(out.twist != 0) or out.gripper is not None:
            self.active_steps += 1
        return replace(out, transcript=transcript)
