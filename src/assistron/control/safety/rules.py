"""The filter's rules as small objects, each with one pure method
``apply(command, state) -> RuleResult``, and the limits' math they use.

A rule is built with its limits (``VelocityLimit(vmax)``, ``PositionLimit(...)``, ...; from a
:class:`~assistron.control.safety.config.SafetyConfig` with :func:`rules_for`) and reads nothing but
its arguments: the command so far (``dof`` velocities + gripper) and :class:`FilterInput`, the
call's validated inputs with the filter's state at the call (e-stop reason, last heartbeat,
gripper to hold). It returns the command it allows and the :class:`Violation` records of what
it changed; a *stop* rule returns zero velocity with the gripper held and ``stop=True``, which
ends the chain. :data:`RULE_ORDER` is the order :class:`~assistron.control.safety.SafetyFilter`
applies them in (the package docstring gives the priorities this order implements).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from assistron.control.safety.config import SafetyConfig, Violation


def clip_velocity_uniform(qd: np.ndarray, vmax: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale ``qd`` uniformly so that ``|qd_i| <= vmax_i``; return (scaled, factor <= 1)."""
    ratio = np.max(np.abs(qd) / vmax) if qd.size else 0.0
    if ratio <= 1.0:
        return qd.copy(), 1.0
    scale = 1.0 / ratio
    return np.clip(qd * scale, -vmax, vmax), scale


def clip_acceleration(
    qd: np.ndarray, qd_prev: np.ndarray, amax: np.ndarray, dt: float
) -> tuple[np.ndarray, float]:
    """Scale ``qd - qd_prev`` uniformly so that ``|Δqd_i| <= amax_i*dt``; return (qd, factor)."""
    step = amax * dt
    change = qd - qd_prev
    ratio = np.max(np.abs(change) / step) if qd.size else 0.0
    if ratio <= 1.0:
        return qd.copy(), 1.0
    scale = 1.0 / ratio
    return np.clip(qd_prev + change * scale, qd_prev - step, qd_prev + step), scale


def braking_velocity(distance: np.ndarray, amax: np.ndarray, dt: float) -> np.ndarray:
    """Largest speed ``v >= 0`` toward a limit ``distance`` away that can still brake in time.

    Executing ``v`` for one period and then decelerating by ``amax*dt`` per period covers at most
    ``v*dt + v^2/(2*amax)``; solving ``<= distance`` gives ``amax*(sqrt(dt^2 + 2d/amax) - dt)``.
    The envelope is invariant: from ``v`` within it, ``v - amax*dt`` is within it one step later.
    Zero for ``distance <= 0``. Always ``<= distance/dt``, so the next position stays inside.
    """
    d = np.maximum(distance, 0.0)
    return amax * (np.sqrt(dt * dt + 2.0 * d / amax) - dt)


def position_velocity_bounds(
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    margin: float,
    vmax: np.ndarray,
    amax: np.ndarray,
    dt: float,
    target: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint velocity interval ``[lo, hi]`` (contains 0) that keeps ``q + qd*dt`` out of the
    margin band and within the braking envelope of both position limits. ``target``: the
    arm's position-servo target where it leads ``q``; each limit then brakes the one of the
    two nearer to it (the arm ends where its servo drives it)."""
    q_up = q if target is None else np.maximum(q, target)
    q_down = q if target is None else np.minimum(q, target)
    hi = np.minimum(vmax, braking_velocity(upper - margin - q_up, amax, dt))
    lo = -np.minimum(vmax, braking_velocity(q_down - (lower + margin), amax, dt))
    return lo, hi


def _outside_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    return float(np.linalg.norm(np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)))


# --------------------------------------------------------------------------- rules


@dataclass(frozen=True)
class FilterInput:
    """What a rule may read: one call's validated inputs (float arrays) and the filter's state
    at the call. ``q_target``: the arm's position-servo target (``RobotStep.position_target``)
    where it leads ``q``, else None. ``held_gripper``: the gripper a stop keeps (the last
    command sent, else the measured one clipped to [0, 1], else 0). ``hold_reason``: this one
    call must stop (a robot fault such as a stale camera or a frozen arm clock), without
    latching."""

    q: np.ndarray
    qd_prev: np.ndarray
    now: float
    tcp_next: np.ndarray | None = None
    q_target: np.ndarray | None = None
    estop_reason: str | None = None
    last_fresh: float | None = None
    held_gripper: float = 0.0
    hold_reason: str | None = None


class RuleResult(NamedTuple):
    """A rule's output: the command it allows, what it changed, and whether it is a stop."""

    command: np.ndarray
    violations: tuple[Violation, ...] = ()
    stop: bool = False


class Rule(abc.ABC):
    """One safety rule: the command it allows given the command so far and the state."""

    @abc.abstractmethod
    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        """``command``: ``dof`` velocities + gripper (float); never modified in place."""


def _stop(command: np.ndarray, state: FilterInput, kind: str, message: str) -> RuleResult:
    out = np.zeros(command.size)
    out[-1] = state.held_gripper
    return RuleResult(out, (Violation(kind, message),), stop=True)


def _with_velocity(command: np.ndarray, qd: np.ndarray) -> np.ndarray:
    return np.concatenate([qd, command[-1:]])


class EStop(Rule):
    """A latched e-stop: zero velocity until the filter is reset; a hold: zero velocity for
    this call only (the robot reported a fault)."""

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        if state.estop_reason is not None:
            msg = f"e-stop latched ({state.estop_reason}): zero velocity"
            return _stop(command, state, "estop", msg)
        if state.hold_reason is not None:
            return _stop(command, state, "hold", f"holding ({state.hold_reason}): zero velocity")
        return RuleResult(command)


class RejectNonFinite(Rule):
    """Any NaN/Inf in the command, the state or the time rejects the whole command."""

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        arrays = (
            ("command", command),
            ("q", state.q),
            ("qd_prev", state.qd_prev),
            ("tcp_next", state.tcp_next),
            ("now", np.array([state.now])),
        )
        bad = [n for n, a in arrays if a is not None and not np.all(np.isfinite(a))]
        if not bad:
            return RuleResult(command)
        msg = f"non-finite values in {', '.join(bad)}: command rejected, zero velocity"
        return _stop(command, state, "nonfinite", msg)


@dataclass(frozen=True, eq=False)
class Watchdog(Rule):
    """No heartbeat yet, or the last one more than ``period`` seconds ago (or in the future):
    the command is stale."""

    period: float

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        if state.last_fresh is None:
            return _stop(command, state, "stale", "stale command: no fresh command received yet")
        age = state.now - state.last_fresh
        if age > self.period * (1 + 1e-9) or age < -1e-9:
            msg = f"stale command: last fresh command {age:.3f} s ago (limit {self.period:.3f} s)"
            return _stop(command, state, "stale", msg)
        return RuleResult(command)


@dataclass(frozen=True, eq=False)
class VelocityLimit(Rule):
    """``|qd_i| <= vmax_i`` by uniform scaling of the whole vector (keeps the direction)."""

    vmax: np.ndarray

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        raw, vmax = command[:-1], self.vmax
        qd, scale = clip_velocity_uniform(raw, vmax)
        if scale >= 1.0:
            return RuleResult(_with_velocity(command, qd))
        out = tuple(
            Violation(
                "velocity",
                f"joint {i + 1} velocity {raw[i]:.3g} rad/s exceeds limit {vmax[i]:.3g}: "
                f"command scaled by {scale:.3g} (to {qd[i]:.3g})",
                int(i),
            )
            for i in np.flatnonzero(np.abs(raw) > vmax)
        )
        return RuleResult(_with_velocity(command, qd), out)


@dataclass(frozen=True, eq=False)
class AccelerationLimit(Rule):
    """``|qd_i - qd_prev_i| <= amax_i*dt`` by uniform scaling of the change; where the previous
    command was itself above ``vmax``, the velocity limit wins."""

    amax: np.ndarray
    dt: float
    vmax: np.ndarray

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        before, qd_prev, amax, vmax = command[:-1], state.qd_prev, self.amax, self.vmax
        qd, ascale = clip_acceleration(before, qd_prev, amax, self.dt)
        out: list[Violation] = []
        if ascale < 1.0:
            acc = (before - qd_prev) / self.dt
            for i in np.flatnonzero(np.abs(acc) > amax * (1 + 1e-12)):
                out.append(
                    Violation(
                        "acceleration",
                        f"joint {i + 1} acceleration {acc[i]:.3g} rad/s^2 exceeds limit "
                        f"{amax[i]:.3g}: change scaled by {ascale:.3g}",
                        int(i),
                    )
                )
        over = np.abs(qd) > vmax
        if np.any(over):
            for i in np.flatnonzero(over):
                out.append(
                    Violation(
                        "velocity_over_acceleration",
                        f"joint {i + 1}: previous velocity {qd_prev[i]:.3g} rad/s above limit "
                        f"{vmax[i]:.3g}; velocity limit overrides acceleration limit",
                        int(i),
                    )
                )
            qd = np.clip(qd, -vmax, vmax)
        return RuleResult(_with_velocity(command, qd), tuple(out))


@dataclass(frozen=True, eq=False)
class PositionLimit(Rule):
    """Per joint: the next position stays out of the ``margin`` band at both limits, within
    the braking envelope (:func:`position_velocity_bounds`); position wins over acceleration
    (the excess is reported)."""

    lower: np.ndarray
    upper: np.ndarray
    margin: float
    vmax: np.ndarray
    amax: np.ndarray
    dt: float

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        qd, q, qd_prev, amax, dt = command[:-1], state.q, state.qd_prev, self.amax, self.dt
        plo, phi = position_velocity_bounds(
            q, self.lower, self.upper, self.margin, self.vmax, amax, dt, state.q_target
        )
        clipped = np.clip(qd, plo, phi)
        out: list[Violation] = []
        for i in np.flatnonzero(clipped != qd):
            side = "upper" if qd[i] > phi[i] else "lower"
            out.append(
                Violation(
                    "position",
                    f"joint {i + 1} at {q[i]:.4f} rad near its {side} limit: velocity "
                    f"{qd[i]:.3g} rad/s limited to {clipped[i]:.3g}",
                    int(i),
                )
            )
            if abs(clipped[i] - qd_prev[i]) > amax[i] * dt * (1 + 1e-9):
                out.append(
                    Violation(
                        "position_over_acceleration",
                        f"joint {i + 1}: braking for the position limit needs "
                        f"{abs(clipped[i] - qd_prev[i]) / dt:.3g} rad/s^2 > {amax[i]:.3g}; "
                        "position limit overrides acceleration limit",
                        int(i),
                    )
                )
        return RuleResult(_with_velocity(command, clipped), tuple(out))


@dataclass(frozen=True, eq=False)
class Workspace(Rule):
    """The predicted next TCP outside the box zeroes the velocity: ``state.tcp_next`` when
    given, else ``fk(q + qd*dt)``, where a motion back toward the box is let through."""

    lower: np.ndarray
    upper: np.ndarray
    dt: float
    fk: Callable[[np.ndarray], np.ndarray] | None = None

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        qd, tcp = command[:-1], state.tcp_next
        outside, out = None, []
        if tcp is not None:
            if np.any(tcp < self.lower) or np.any(tcp > self.upper):
                outside = f"predicted TCP {np.round(tcp, 3).tolist()} outside workspace box"
        elif self.fk is not None:
            nxt = np.asarray(self.fk(state.q + qd * self.dt), dtype=float)
            d_next = _outside_distance(nxt, self.lower, self.upper)
            if not math.isfinite(d_next):
                outside = "forward kinematics returned non-finite TCP"
            elif d_next > 0.0:
                d_now = _outside_distance(
                    np.asarray(self.fk(state.q), dtype=float), self.lower, self.upper
                )
                if not d_next < d_now:
                    outside = f"predicted TCP {np.round(nxt, 3).tolist()} outside workspace box"
                else:
                    msg = (
                        f"TCP outside workspace box by {d_now:.3f} m: motion back toward it allowed"
                    )
                    out.append(Violation("workspace", msg))
        if outside is None:
            return RuleResult(command, tuple(out))
        out.append(Violation("workspace", f"{outside}: zero velocity"))
        return RuleResult(_with_velocity(command, np.zeros(qd.size)), tuple(out))


class GripperRange(Rule):
    """The gripper command clipped to [0, 1]."""

    def apply(self, command: np.ndarray, state: FilterInput) -> RuleResult:
        grip = float(command[-1])
        safe = min(max(grip, 0.0), 1.0)
        if safe == grip:
            return RuleResult(np.concatenate([command[:-1], [safe]]))
        msg = f"gripper command {grip:.3g} clipped to {safe:.3g}"
        return RuleResult(np.concatenate([command[:-1], [safe]]), (Violation("gripper", msg),))


RULE_ORDER = (
    EStop,
    RejectNonFinite,
    Watchdog,
    VelocityLimit,
    AccelerationLimit,
    PositionLimit,
    Workspace,
    GripperRange,
)
"""The order the filter applies its rules in: stop events first (a stop ends the chain), then
velocity, acceleration, position (which may undo acceleration), workspace (which may zero all),
and the gripper."""


def rules_for(
    cfg: SafetyConfig, fk: Callable[[np.ndarray], np.ndarray] | None = None
) -> tuple[Rule, ...]:
    """The rules of ``cfg`` (and ``fk`` for the workspace), in :data:`RULE_ORDER`."""
    vmax, amax, dt = cfg.vmax, cfg.amax, cfg.dt
    wlo, whi = np.asarray(cfg.workspace_lower), np.asarray(cfg.workspace_upper)
    return (
        EStop(),
        RejectNonFinite(),
        Watchdog(cfg.watchdog_periods * cfg.dt),
        VelocityLimit(vmax),
        AccelerationLimit(amax, dt, vmax),
        PositionLimit(cfg.lower, cfg.upper, cfg.position_margin, vmax, amax, dt),
        Workspace(wlo, whi, dt, fk),
        GripperRange(),
    )
