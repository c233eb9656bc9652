"""Goal-directed simulated users that drive the same interfaces a person does.

A :class:`SimulatedUser` is four parts, each in its own module and unit-tested on its own:
**intent** (:mod:`assistron.users.intent`: where the person wants the hand to go, planned like
the scripted expert but in TCP poses only), **humanizer** (:mod:`assistron.users.humanizer`:
reaction delay, heading noise, stick lag, pushing harder when the robot resists), **gamepad
encoder** (:mod:`assistron.users.gamepad`: the twist as stick deflections through the real Xbox
map) and **drive policy** (:mod:`assistron.users.drive`: when to wait, take over, press A/B,
speak a prompt in the person's own words, or give up on a sub-task). Whether the user drives all
the time comes from the method's ``user_drives`` (:mod:`assistron.control.methods`); active-control
time is an outcome, not an input (``docs/decisions.md``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from assistron.control.methods import Method, get_method
from assistron.core.interfaces import Mode, UserInput
from assistron.core.kinematics import joint_dofs, site_jacobian
from assistron.sim.scene import ARM_JOINTS, TCP_SITE
from assistron.sim.subtasks import aim_point, check_names, get_subtask, is_done, subtask_names
from assistron.teleop.mapping import DEFAULT_MAP, GamepadMap
from assistron.users import drive
from assistron.users.gamepad import GamepadEncoder
from assistron.users.humanizer import Humanizer, push_fraction, push_through
from assistron.users.intent import ExpertIntent, person_expert_config
from assistron.users.profiles import UserProfile


class SimulatedUser:
    """A person at the gamepad and microphone, simulated (see the module docstring).

    ``env``: the unwrapped :class:`~assistron.sim.env.SceneRecoveryEnv` (privileged state).
    ``method``: a :class:`~assistron.control.methods.Method` or its name. ``hear``: optional
    ``text -> transcript`` (e.g. espeak-ng + Whisper); default: the exact text.
    """

    def __init__(
        self,
        env: Any,
        user: UserProfile,
        method: str | Method = "assistron",
        subtasks: tuple[str, ...] | None = None,
        seed: int = 0,
        gmap: GamepadMap = DEFAULT_MAP,
        hear: Callable[[str], str] | None = None,
        max_retries: int = 2,
        control_hz: float = 15.0,
    ) -> None:
        self.env, self.user, self.method, self.gmap = env, user, get_method(method), gmap
        self.subtasks = check_names(subtasks or subtask_names())
        self.rng = np.random.default_rng(seed)
        self.hear, self.dt, self.max_retries = hear, 1.0 / control_hz, max_retries
        m = env.model
        self._site, self._dofs = m.site(TCP_SITE).id, joint_dofs(m, ARM_JOINTS)
        delay = max(0, round(user.reaction_delay_s / self.dt))
        self.humanizer = Humanizer(
            delay, user.heading_noise_deg, user.lag_tau_s, user.gain, self.dt, self.rng
        )
        self.encoder = GamepadEncoder(gmap, user.speed_fraction, user.both_sticks)
        self.intent = ExpertIntent(
            env,
            person_expert_config(user.reaction_delay_s, user.lag_tau_s, control_hz),
            self._site,
            self._dofs,
            control_hz,
        )
        self._task_i, self._task_start = 0, None
        self._frontier = 0  # the first sub-task not yet worked on
        self._finished: set[str] = set()  # seen done by the person (re-checked later)
        self._speak_until, self._spoken_for, self._spoke_at = -1.0, -1, 0.0
        self._pending_transcript: str | None = None
        self._prompted_failures = 0  # the sub-task's failure count at the last prompt (R3)
        self._last_grip_intent = 0.0
        self._press: drive.ButtonPress | None = None
        self._active_until, self._bad_since = -1.0, None
        self._in_handover = self._drove_last = False
        self._seen_mode: Mode | None = None  # the mode shown on the previous read
        self._mode_before: Mode | None = None  # ... and on the one before (a switch?)
        self._stuck_s, self._last_cmd = 0.0, np.zeros(6)
        self._astray_window = max(2, round(drive.ASTRAY_S / self.dt))
        self._auto_dist: deque[float] = deque(maxlen=self._astray_window)
        self._watched_aim: str | None = None
        self.active_steps = self.talk_steps = 0
        self.phase = "start"
        self.intent.start(self.subtask)

    @property
    def subtask(self) -> str | None:
        """The sub-task the user is working on (None when all are done)."""
        return self.subtasks[self._task_i] if self._task_i < len(self.subtasks) else None

    @property
    def aim(self) -> str | None:
        """The body the person works toward now: the sub-task's object, or the one its plan
        is on (the drawer handle while the grape plan opens the drawer); None when done."""
        name = self.subtask
        return None if name is None else self.intent.focus or get_subtask(name).object

    # ----------------------------------------------------------------- progress
    def _next_subtask(self, now: float) -> None:
        """On to the next sub-task: one finished before and undone since (redone), else the
        first not yet worked on (:func:`drive.next_subtask`)."""
        if self._task_i == self._frontier:
            self._frontier += 1
        m, d = self.env.model, self.env.data
        holds = {name: is_done(name, m, d) for name in self._finished}
        self._task_i = drive.next_subtask(self.subtasks, self._frontier, self._finished, holds)
        self._task_start = now
        self.intent.start(self.subtask)
        self._prompted_failures = 0

    def _progress(self, now: float) -> None:
        """Move on when the sub-task is done (and the person, at a pad, let go of what was in
        hand: :func:`drive.finishing_in_hand`), its object fell off the table, or the person
        gives up on it (time budget, retries); at each move on, re-check what was finished."""
        name = self.subtask
        if name is None:
            return
        done = is_done(name, self.env.model, self.env.data)
        pressing = self._press is not None
        if done and self.method.joystick:
            if drive.finishing_in_hand(self._last_grip_intent, pressing, self.phase):
                return
        if done or self.intent.lost:
            if done:
                self._finished.add(name)
            self.intent.lost = False
            self._next_subtask(now)
            return
        if self._task_start is None:
            self._task_start = now
        if drive.gives_up(
            now - self._task_start,
            self.user.give_up_s,
            self.intent.retries,
            self.max_retries,
            self.method.joystick,
        ):
            self._finished.discard(name)  # given up on a redo: not redone again
            self._next_subtask(now)

    # ------------------------------------------------------------------ acting
    def _tcp_velocity(self) -> np.ndarray:
        """Linear velocity (m/s) of the TCP now, as a person sees the robot move."""
        m, d = self.env.model, self.env.data
        return site_jacobian(m, d, self._site, self._dofs)[:3] @ d.qvel[self._dofs]

    def _speech(self, now: float) -> tuple[bool, str | None]:
        """(push-to-talk held, transcript delivered this tick) for the voice methods."""
        name = self.subtask
        if not self.method.voice or name is None:
            return False, None
        since = now - self._spoke_at
        voice_only = self.method.user_drives == "never"
        if voice_only:  # voice is the only way to act: say it again
            repeats, wait = True, self.user.reprompt_s
        else:  # shared autonomy: say it again when the robot goes astray on its own
            repeats = drive.goes_astray(self._auto_dist, self._astray_window)
            wait = drive.REPROMPT_COOLOFF_S
        failures = self.intent.failures
        failed = since > drive.REPROMPT_COOLOFF_S and drive.reprompt_after_failure(
            failures, self._prompted_failures, every=voice_only
        )
        if drive.prompt_due(self._spoken_for, self._task_i, since, wait, repeats) or failed:
            self._spoken_for, self._spoke_at = self._task_i, now
            self._prompted_failures = failures
            self._speak_until = now + self.user.speak_s
            phrases = get_subtask(name).user_phrases
            text = phrases[self.user.prompt_style % len(phrases)]
            self._pending_transcript = self.hear(text) if self.hear else text
        if now < self._speak_until:
            return True, None
        transcript, self._pending_transcript = self._pending_transcript, None
        return False, transcript

    def _watch_robot(self, mode: Mode | None) -> None:
        """Remember how far the hand is from what the person aims at while the robot drives
        (AUTO); a new aim (the drawer done, on to the grape) starts the record afresh."""
        name, aim = self.subtask, self.aim
        if mode != Mode.AUTO or name is None or aim != self._watched_aim:
            self._auto_dist.clear()
        self._watched_aim = aim
        if mode != Mode.AUTO or name is None:
            return
        m, d = self.env.model, self.env.data
        goal = aim_point(name, aim, m, d)
        self._auto_dist.append(float(np.linalg.norm(d.site_xpos[self._site] - goal)))

    def _button(self, grip_intent: float, now: float) -> str | None:
        """The gripper button held this tick, pressed after the reaction delay on a change."""
        changed = None
        if grip_intent != self._last_grip_intent:
            self._last_grip_intent = changed = grip_intent
        self._press = drive.schedule_press(self._press, changed, now, self.user.reaction_delay_s)
        held, finished = drive.press_state(self._press, now, holds=self.method.joystick)
        if finished:
            self._press = None
            self._in_handover = False  # the grasp / release the system asked for is done
        return held

    def _drives(self, intent: np.ndarray, robot_v: np.ndarray, now: float, mode, grip) -> bool:
        """Whether the person takes the stick this tick (the method's ``user_drives``)."""
        rule = self.method.user_drives
        if rule != "when_needed":
            return rule == "always"
        self._in_handover = drive.in_handover(
            self._in_handover, mode, self._drove_last, self._mode_before
        )
        over, self._bad_since = drive.patience_over(
            drive.robot_wrong(intent, robot_v, mode), self._bad_since, now, self.user.patience_s
        )
        if over:
            self._active_until = now + self.user.correct_s
        return drive.takes_over(
            self._in_handover,
            over,
            now,
            self._active_until,
            grip is not None,
            drive.takes_over_for_good(self.intent.failures),
        )

    def read(
        self, observation: Mapping[str, Any], now: float, mode: Mode | None = None
    ) -> UserInput:
        """The user's input for this tick (the loop's :class:`UserInterface`)."""
        self._mode_before, self._seen_mode = self._seen_mode, mode
        self._progress(now)
        if drive.deliberating(now, self._task_start, self.user.plan_s):
            self._last_cmd, self._drove_last = np.zeros(6), False
            return UserInput()
        intent = self.intent.next(self._last_grip_intent)
        self.phase = intent.phase
        robot_v = self._tcp_velocity()
        self._stuck_s = drive.stuck_time(self._stuck_s, self._last_cmd, robot_v, self.dt)
        g, u = self.gmap, self.user
        pushed = push_through(intent.twist, g.max_linear_speed, g.max_angular_speed, self._stuck_s)
        twist = self.humanizer.step(pushed)
        self._watch_robot(mode)
        talk, transcript = self._speech(now)
        if talk:
            self.talk_steps += 1
            return self.encoder.encode(np.zeros(6), None, True)
        grip = self._button(intent.gripper, now)
        if self._press is not None:  # wait for the gripper before moving on (a person would)
            twist = np.zeros(6)
        driving = self._drives(intent.twist, robot_v, now, mode, grip)
        self._drove_last = driving
        if not driving:
            self._last_cmd = np.zeros(6)
            return UserInput(transcript=transcript)
        out = self.encoder.encode(
            twist, grip, False, push_fraction(u.speed_fraction, self._stuck_s)
        )
        self._last_cmd = np.asarray(out.twist, dtype=float)
        if np.any(out.twist != 0) or out.gripper is not None:
            self.active_steps += 1
        return replace(out, transcript=transcript)
