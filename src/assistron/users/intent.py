"""Intent: where a simulated person wants the hand to go, tick by tick.

The person knows the goal scene (privileged object poses, as a person sees the table and the
goal image) and plans like the scripted expert of :mod:`assistron.sim.expert`, but in TCP poses
only, as one thinks at a gamepad (:class:`CartesianExpert`). Each tick :meth:`ExpertIntent.next`
returns the TCP twist the plan commands (``J(q) dq``), the gripper it wants and the phase.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from assistron.core.kinematics import site_jacobian
from assistron.sim import expert
from assistron.sim.subtasks import get_subtask, is_done

HUMAN_GRASP_TOL = 0.012
"""Distance (m) to the grasp point at which a simulated user presses A."""

DESCEND_ALIGN_M = 0.015
"""Sideways error (m) above which a person stops going down near the grasp point."""

DESCEND_CLEARANCE_M = 0.04
"""Height above the grasp point (m) below which a person only descends when lined up."""

PHASE_TIMEOUT_S = 30.0
"""A person who has not reached a way-point of their plan in this long stops aiming at it and
goes on with the plan's next step (about twice the longest way-point move of the slowest
profile: 0.5 m across the table at 25% of the pad's 0.15 m/s is 13 s, plus the final approach)."""


def _point(target: Any) -> np.ndarray:
    """A way-point given as a point or as a callable returning one (read now)."""
    return np.asarray(target() if callable(target) else target, float)


@dataclass(frozen=True)
class Intent:
    """This tick's wish: a base-frame TCP twist (6,), the gripper (0 open .. 1 closed), the
    phase of the plan ("done" when there is nothing left to do)."""

    twist: np.ndarray
    gripper: float
    phase: str


def descend_like_a_person(twist: np.ndarray, tcp: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Adjust one descent twist as a person at a gamepad would.

    Within ``DESCEND_CLEARANCE_M`` above the grasp point, a sideways error above
    ``DESCEND_ALIGN_M`` stops the downward motion (and, lower than half the clearance, lifts
    the hand back up) while the sideways correction goes on; the scripted expert's straight-line
    descent instead lands the fingers on the handle or the cabinet top whenever heading noise
    has pushed the hand a few centimetres off, and then pushes into it for good.
    """
    side = float(np.linalg.norm(tcp[:2] - goal[:2]))
    height = float(tcp[2] - goal[2])
    if side <= DESCEND_ALIGN_M or height >= DESCEND_CLEARANCE_M:
        return twist
    out = np.array(twist, dtype=float)
    lift = 0.03 if height < DESCEND_CLEARANCE_M / 2 else 0.0
    out[2] = max(out[2], lift)
    return out


def retreat_passed(
    tcp: np.ndarray, released_at: np.ndarray | None, waypoint: np.ndarray, tol: float
) -> bool:
    """Is a person backing away from what they let go at ``released_at`` done? Once the hand
    is as far from that point as the retreat's ``waypoint`` is (less the way-point tolerance
    ``tol``), wherever the hand is: a hand someone else already took away is not brought back.
    Without a release to back away from (None) only the way-point itself ends the retreat."""
    if released_at is None:
        return False
    return float(np.linalg.norm(tcp - released_at)) >= (
        float(np.linalg.norm(waypoint - released_at)) - tol
    )


CONTACT_APPROACHES = frozenset({"descend", "insert", "pull"})
"""The approaches a grasp or a release follows (the descent, the lowering, the drawer's pull)."""

STALL_NEAR_M, STALL_PROGRESS_M, STALL_S = 0.03, 0.005, 2.0
"""Rule R2 (docs/calibration.md): a contact approach has stalled near its goal when the hand is
within ``STALL_NEAR_M`` of it and got less than ``STALL_PROGRESS_M`` closer in ``STALL_S``."""


def stalled_near(distances: Sequence[float], window: int) -> bool:
    """Has the hand stalled near the goal (rule R2)? ``distances``: the hand's distance to the
    approach's goal, one per tick, the last ``window`` ticks spanning ``STALL_S``. True once
    the latest is within ``STALL_NEAR_M`` and at most ``STALL_PROGRESS_M`` below the one
    ``window - 1`` ticks earlier: the person tries the grasp or release from there."""
    if len(distances) < window:
        return False
    now = distances[-1]
    return now <= STALL_NEAR_M and distances[-window] - now < STALL_PROGRESS_M


class CartesianExpert(expert.Expert):
    """The scripted expert, thinking in TCP poses only (as a person on a gamepad does).

    ``descent_goal``: the grasp point while a descent step is being yielded, else None.
    ``timeouts``: way-points given up at the person's ``phase_timeout`` (a failure the person
    sees, rule R3). ``control_hz``: the rate the plan is stepped at (the stall window of R2).

    The expert's joint-space moves (used for the upright insertions) become Cartesian moves to
    the same TCP pose: a gamepad user cannot pick one of the arm's redundant configurations,
    so waiting for a joint-space tolerance would never end.
    """

    def __init__(self, env: Any, cfg: expert.ExpertConfig, control_hz: float = 15.0) -> None:
        super().__init__(env, cfg)
        self.control_hz = control_hz
        self.descent_goal: np.ndarray | None = None
        self.released_at: np.ndarray | None = None
        """Where the TCP was when the person last let go of something (a release)."""
        self.timeouts = 0

    def move(self, subtask, phase, target, rot, speed=None, tol=None, timeout=None):
        """A person does not climb back to a hover way-point the robot already passed:
        an approach is done once the TCP is above the target (within 4 cm sideways),
        lower than the way-point and roughly oriented. Nor do they go back to back away
        from what they let go: a retreat is done once the hand is clear of the release
        point (:func:`retreat_passed`). A contact approach (``CONTACT_APPROACHES``) that
        stalls near its goal ends there (:func:`stalled_near`, rule R2): the grasp or release
        that follows is tried. In a descent a person lines up above the grasp point before
        going the last centimetres down, and backs up when the fingers sit on something
        (``descent_goal`` tells :class:`ExpertIntent` to apply :func:`descend_like_a_person`
        to the step's twist). A way-point the expert set no timeout for is given up after
        ``cfg.phase_timeout`` steps and counted in ``timeouts``."""
        if phase == "descend":  # "close enough to grasp" for a person, not 4 mm
            tol = max(tol or 0.0, HUMAN_GRASP_TOL)
        inner = super().move(subtask, phase, target, rot, speed, tol, timeout)
        if timeout is None:
            inner = self._counting_timeout(inner, self.cfg.phase_timeout)
        if phase in CONTACT_APPROACHES:
            inner = self.until_stalled_near(inner, target)
        if phase == "descend":
            inner = self._with_descent_goal(inner, target)
        elif phase == "approach":
            inner = self.until_passed(inner, target, rot)
        elif phase == "retreat":
            inner = self.until_clear(inner, target)
        yield from inner

    def _counting_timeout(self, steps: Iterator[Any], limit: int) -> Iterator[Any]:
        """``steps``; one more in ``timeouts`` if they ran the full ``limit`` (given up)."""
        n = 0
        for step in steps:
            n += 1
            yield step
        if n >= limit:
            self.timeouts += 1

    def _with_descent_goal(self, steps: Iterator[Any], target: Any) -> Iterator[Any]:
        """``steps`` of a descent with ``descent_goal`` set to its grasp point while each is
        out (None after the descent)."""
        for step in steps:
            self.descent_goal = _point(target)
            yield step
        self.descent_goal = None

    def until_stalled_near(self, steps: Iterator[Any], target: Any) -> Iterator[Any]:
        """``steps`` of a contact approach to ``target`` until :func:`stalled_near`."""
        window = max(2, round(STALL_S * self.control_hz) + 1)
        dists: deque[float] = deque(maxlen=window)
        for step in steps:
            dists.append(float(np.linalg.norm(self.ik.tcp()[0] - _point(target))))
            if stalled_near(dists, window):
                return
            yield step

    def until_clear(self, steps: Iterator[Any], target: Any) -> Iterator[Any]:
        """``steps`` of a retreat to ``target`` until :func:`retreat_passed`."""
        for step in steps:
            if retreat_passed(self.ik.tcp()[0], self.released_at, _point(target), self.cfg.pos_tol):
                return
            yield step

    def hold_gripper(self, subtask, phase, value, rot):
        if phase == "release":
            self.released_at = self.ik.tcp()[0]
        yield from super().hold_gripper(subtask, phase, value, rot)

    def move_joints(self, subtask, phase, q_goal, speed=0.8, tol=0.02, timeout=None):
        p, r = self.ik.fk(np.asarray(q_goal, float))
        yield from self.move(subtask, phase, p, r.copy(), speed=0.12, tol=0.01)

    def hold_gripper_joint(self, subtask, phase, value, q):
        _, r = self.ik.fk(np.asarray(q, float))
        yield from self.hold_gripper(subtask, phase, value, r.copy())


def person_expert_config(
    reaction_delay_s: float, lag_tau_s: float, control_hz: float = 15.0
) -> expert.ExpertConfig:
    """The expert's gains for a person: loose way-points, a gentler loop the slower they
    react (``gain * (delay + lag) <= 0.8`` keeps the delayed servo from oscillating), and
    ``PHASE_TIMEOUT_S`` per way-point (in control steps at ``control_hz``) where the expert
    itself sets none."""
    gain = min(4.0, 0.8 / max(reaction_delay_s + lag_tau_s, 1e-3))
    return expert.ExpertConfig(
        phase_timeout=max(1, round(PHASE_TIMEOUT_S * control_hz)),
        pos_tol=0.015,
        rot_tol=0.12,
        pos_gain=gain,
        rot_gain=min(3.0, gain),
    )


class ExpertIntent:
    """The person's plan for one sub-task at a time (see the module docstring).

    When the plan for the sub-task runs out without success (the robot or the user fumbled),
    or the sub-task comes undone after its plan ran out, the person starts it over
    (``retries`` counts that; with the sub-task holding there is nothing to do: "done"); an
    object knocked off the table sets ``lost`` (a person gives that sub-task up, see
    :mod:`assistron.users.drive`).
    ``failures`` counts what the person saw go wrong on the sub-task since :meth:`start`
    (rule R3): the restarts and the way-points given up at the phase timeout.
    """

    def __init__(
        self,
        env: Any,
        config: expert.ExpertConfig,
        site: int,
        dofs: np.ndarray,
        control_hz: float = 15.0,
    ) -> None:
        self.env, self.config, self.site, self.dofs = env, config, site, dofs
        self.control_hz = control_hz
        self.retries = 0
        self.lost = False
        self.subtask: str | None = None
        self._gen: Iterator[Any] | None = None
        self._expert: CartesianExpert | None = None
        self._timeouts_before = 0  # way-points given up in earlier attempts of the sub-task

    def start(self, subtask: str | None, reset_retries: bool = True) -> None:
        """Plan ``subtask`` from the current state (None: nothing left to do); with
        ``reset_retries`` False it is another attempt of the same sub-task (the failure
        count goes on)."""
        if reset_retries:
            self.retries = self._timeouts_before = 0
        elif self._expert is not None:
            self._timeouts_before += self._expert.timeouts
        self.subtask = subtask
        self._gen = None
        self._expert = None
        if subtask is not None:
            self._expert = CartesianExpert(self.env, self.config, self.control_hz)
            self._gen = get_subtask(subtask).routine(self._expert, subtask)

    def _undone(self) -> bool:
        """A sub-task to work on that does not hold (its object still on the table)."""
        if self.subtask is None or self.lost:
            return False
        return not is_done(self.subtask, self.env.model, self.env.data)

    @property
    def failures(self) -> int:
        """Failed attempts plus way-points given up, on this sub-task since :meth:`start`."""
        now = 0 if self._expert is None else self._expert.timeouts
        return self.retries + self._timeouts_before + now

    @property
    def focus(self) -> str | None:
        """The body the plan works on now (the drawer while a grape plan opens it; None
        before the plan reached a grasp or for no plan)."""
        return None if self._expert is None or self._gen is None else self._expert.focus

    def next(self, last_gripper: float) -> Intent:
        """This tick's intent; ``last_gripper`` is kept when there is nothing to do."""
        for _ in range(2):
            if self._gen is None:  # no plan: nothing to do, or another attempt
                if not self._undone():
                    break
                self.retries += 1
                self.start(self.subtask, reset_retries=False)
            try:
                step = next(self._gen)
            except StopIteration:  # the plan ran out: done, or another attempt (above)
                self._gen = None
                continue
            except expert.ObjectAbsent:
                self.lost = True
                self._gen = None
                break
            jac = site_jacobian(self.env.model, self.env.data, self.site, self.dofs)
            twist = jac @ np.asarray(step.action[:7], float)
            goal = self._expert.descent_goal
            if goal is not None:
                twist = descend_like_a_person(twist, self.env.data.site_xpos[self.site], goal)
            return Intent(twist, float(step.action[7]), step.phase)
        return Intent(np.zeros(6), last_gripper, "done")
