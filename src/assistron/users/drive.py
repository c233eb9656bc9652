"""The simulated person's decisions: when to wait, take over, press a button, speak, give up.

Each rule is a small pure function of what the person can see (the robot's hand velocity, the
mode on the screen, the clock) and a little remembered state; :class:`SimulatedUser` applies
them once per tick. Which rules apply depends on the method's ``user_drives``
(:mod:`assistron.control.methods`): never (voice only), always (the joystick baselines) or when
needed (shared autonomy: take the stick when the robot goes wrong, stalls or hands over).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from assistron.core.interfaces import Mode

GRIP_PRESS_S = 0.7
"""How long a simulated user holds A / B (the gripper needs ~0.5 s to close)."""

STUCK_COMMAND_MPS = 0.005
"""Commanded hand speed (m/s) below which the person is not judging the robot's response."""


def stuck_time(stuck_s: float, commanded: np.ndarray, robot_v: np.ndarray, dt: float) -> float:
    """Time the robot has moved at < half the person's commanded speed: grows by ``dt`` while
    it lags, shrinks twice as fast while it follows (the input of ``push_through``)."""
    cmd = float(np.linalg.norm(commanded[:3]))
    moving = float(np.linalg.norm(robot_v))
    if cmd > STUCK_COMMAND_MPS and moving < 0.5 * cmd:
        return stuck_s + dt
    return max(0.0, stuck_s - 2 * dt)


def moving_wrong(intent: np.ndarray, robot_v: np.ndarray) -> bool:
    """Does the hand go the wrong way (cos < 0.3 to the intent) or much too slowly (< 20%)?

    With nothing to do in translation (< 1 cm/s wanted) the person judges nothing."""
    want = intent[:3]
    speed = float(np.linalg.norm(want))
    if speed < 0.01:
        return False
    cos = float(robot_v @ want) / (speed * (np.linalg.norm(robot_v) + 1e-9))
    return cos < 0.3 or np.linalg.norm(robot_v) < 0.2 * speed


def robot_wrong(intent: np.ndarray, robot_v: np.ndarray, mode: Mode | str | None) -> bool:
    """Is the robot, driving itself, going wrong (:func:`moving_wrong`)? Judged only in AUTO
    (or with no mode shown): in ASSIST the arm moves only as the person drives it, and stands
    still in the hold after they let go, so a still arm there is no robot failing them (judged
    there, the clock ran through the hold and AUTO was retaken the moment it came back)."""
    if mode is not None and mode != Mode.AUTO:
        return False
    return moving_wrong(intent, robot_v)


def patience_over(
    bad: bool, bad_since: float | None, now: float, patience_s: float
) -> tuple[bool, float | None]:
    """Has the robot been wrong for ``patience_s`` without a break? Returns (over, bad_since)."""
    if not bad:
        return False, None
    since = now if bad_since is None else bad_since
    return now - since >= patience_s, since


_UNSEEN = object()


def in_handover(
    was: bool, mode: Mode | str | None, drove_last: bool, before: Any = _UNSEEN
) -> bool:
    """A handover is the system switching to ASSIST while the person was idle; it lasts until
    the grasp / release it asked for (or until the mode leaves ASSIST). Driving keeps the mode
    in ASSIST by itself, so ASSIST alone is no reason to keep driving.

    ``before``: the mode shown the tick before ``mode``. ASSIST that only goes on after the
    person let go (the arbitration's ASSIST hold) is no switch, so no handover: the person
    just stopped driving. Without ``before`` (the rule up to fixture v5) every idle tick in
    ASSIST counted as a handover, so with the 1 s hold each pause after the person's own
    input looked like the system asking them to drive, and they drove until their next
    gripper press.
    """
    if mode != Mode.ASSIST:
        return False
    if drove_last:
        return was
    switched = before is _UNSEEN or before != Mode.ASSIST
    return True if switched else was


def gives_up(
    elapsed_s: float, give_up_s: float, retries: int, max_retries: int, can_drive: bool
) -> bool:
    """Move on to the next sub-task: over the time budget, or out of tries (a person who
    drives; a voice-only person's plan running out says nothing)."""
    return elapsed_s > give_up_s or (can_drive and retries > max_retries)


def next_subtask(
    order: Sequence[str], frontier: int, finished: Collection[str], holds: Mapping[str, bool]
) -> int:
    """The index in ``order`` of the sub-task a person works on next. A person re-checks what
    they finished: the first sub-task in ``finished`` (seen done) that no longer ``holds``
    (someone else undid it: a drawer pushed shut) is redone; else ``frontier``, the first
    sub-task not yet worked on (``len(order)``: nothing left)."""
    for i, name in enumerate(order[:frontier]):
        if name in finished and not holds.get(name, False):
            return i
    return frontier


def finishing_in_hand(grip_wanted: float, pressing: bool, phase: str) -> bool:
    """Is a person whose sub-task now holds still finishing the manipulation in hand? While
    they keep the gripper closed (``grip_wanted`` > 0.5), a button press is under way, or their
    plan is releasing or backing away: a person lets go of the drawer handle and backs away
    before reaching for the grape (moving on with the handle in the fingers dragged the drawer
    shut). The sub-task is left once this is False."""
    return grip_wanted > 0.5 or pressing or phase in ("release", "retreat")


ASTRAY_M, ASTRAY_S = 0.05, 3.0
"""The robot "goes astray" when, driving on its own, it takes the hand this much farther from
the sub-task's goal within this long."""

REPROMPT_COOLOFF_S = 10.0
"""Shortest time between two prompts a person says because the robot went astray."""


def goes_astray(distances: Sequence[float], window: int) -> bool:
    """Over the last ``window`` ticks of the robot driving (AUTO), did the hand get
    ``ASTRAY_M`` farther from the goal than it was at the start of them?"""
    if len(distances) < window:
        return False
    return distances[-1] - distances[-window] > ASTRAY_M


def deliberating(now: float, task_start: float | None, plan_s: float) -> bool:
    """A person starting a sub-task first looks at the goal and plans, hands off the controls,
    for ``plan_s`` seconds."""
    return task_start is not None and now - task_start < plan_s


def prompt_due(
    spoken_for: int, task_index: int, since_spoken_s: float, reprompt_s: float, repeats: bool
) -> bool:
    """Say the instruction: a new sub-task started, or (voice-only users, who have no other
    way to act) no progress for ``reprompt_s``."""
    return spoken_for != task_index or (repeats and since_spoken_s > reprompt_s)


@dataclass
class ButtonPress:
    """A pending gripper press: A (grasp) or B (release) from ``at`` for ``GRIP_PRESS_S``."""

    at: float
    button: str


def schedule_press(
    pending: ButtonPress | None, changed_to: float | None, now: float, delay_s: float
) -> ButtonPress | None:
    """A change of the wanted gripper schedules a press after the reaction delay."""
    if changed_to is None:
        return pending
    return ButtonPress(now + delay_s, "a" if changed_to > 0.5 else "b")


def press_state(press: ButtonPress | None, now: float, holds: bool) -> tuple[str | None, bool]:
    """(button held now, press finished). A person holds the button ``GRIP_PRESS_S`` (a wide
    object stops the fingers early, so the opening is no signal of "done"); a voice-only
    person (``holds`` False) has no buttons, the press just lapses."""
    if press is None or now < press.at:
        return None, False
    if now < press.at + GRIP_PRESS_S and holds:
        return press.button, False
    return None, True


def takes_over(
    handover: bool,
    wrong: bool,
    now: float,
    active_until: float,
    pressing: bool,
    for_good: bool = False,
) -> bool:
    """Shared autonomy: the person drives during a handover, when the robot went wrong, for
    the rest of an intervention (``active_until``), while pressing a gripper button, and
    every tick once they stopped waiting for the robot (``for_good``:
    :func:`takes_over_for_good`)."""
    return handover or wrong or now < active_until or pressing or for_good


REPROMPT_AFTER_FAILURES, TAKE_OVER_AFTER_FAILURES = 1, 2
"""Rule R3 (docs/calibration.md): the failure on a sub-task after which a person says the
instruction again, and the count after which one who shares control drives the rest of it."""


def reprompt_after_failure(failures: int, prompted_at: int, every: bool) -> bool:
    """Rule R3: say the instruction again for a failure no prompt answered yet
    (``prompted_at``: the sub-task's failure count at the last prompt): after its first
    failure, or after each one for a person who has no other way to act (``every``: voice
    only). The caller keeps the re-prompt cool-off."""
    return failures > prompted_at and (every or failures == REPROMPT_AFTER_FAILURES)


def takes_over_for_good(failures: int) -> bool:
    """Rule R3: after ``TAKE_OVER_AFTER_FAILURES`` failures on a sub-task a person who shares
    control stops waiting for the robot and drives the rest of the sub-task themselves."""
    return failures >= TAKE_OVER_AFTER_FAILURES
