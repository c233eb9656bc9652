"""Safety layer between every policy and every robot (simulation included).

Commands are DROID actions: ``dof`` joint velocities (rad/s) followed by one gripper position
(0 open .. 1 closed), executed at ``1/dt`` Hz (15 Hz). :class:`SafetyFilter` turns any command
into one that is finite and within limits, and says what it changed and why. Joints are numbered
from 1 in messages (Franka's A1..A7), array indices from 0.

Rules, in priority order (a higher rule wins where two cannot both hold):

1. **Stop events give exactly zero velocity** (gripper held): latched e-stop (until
   :meth:`SafetyFilter.reset`), non-finite values anywhere in the inputs (the whole command is
   rejected), and the watchdog (no :meth:`SafetyFilter.heartbeat` within ``watchdog_periods``
   control periods). Zero is always inside the position and velocity bounds, but it may exceed
   the acceleration limit: a stop is a stop.
2. **Joint position limits** with a margin: the next position ``q + qd*dt`` never enters the
   band of width ``position_margin`` at either limit, and a joint inside that band (or beyond the
   limit) may only move away from it. The bound includes a braking envelope: the velocity toward
   a limit is capped so that the joint can still stop before the margin while decelerating at the
   acceleration limit (``v^2 / (2a) + v*dt <= d``). Starting from a state inside this envelope the
   acceleration limit therefore never has to be broken to respect the position limit; from a
   state outside it (e.g. a hand-over to this filter at full speed near a limit) position safety
   wins and the acceleration excess is reported. Clipping here is per joint, so other joints keep
   moving along a limit (uniform scaling would freeze the whole arm as soon as one joint touches
   its margin, which makes a joystick user unable to slide away).
3. **Workspace** (Cartesian box for the TCP): if the predicted next TCP position is outside the
   box, the velocity is zeroed. With a forward-kinematics callable the prediction uses the filtered
   velocity, and a command that brings an already-outside TCP closer to the box is let through
   (recovery); with only a caller-supplied ``tcp_next`` no such judgement is possible.
4. **Velocity limits**: the whole vector is scaled uniformly by the largest factor that brings
   every joint within its limit, so the joint-space direction (and, to first order, the Cartesian
   direction of the user's twist) is kept; per-joint clipping would bend the path.
5. **Acceleration limits** relative to the previous command: the change ``qd - qd_prev`` is scaled
   uniformly (keeping the direction of the change) to fit ``|Δqd_i| <= a_i*dt``.

The gripper is clipped to [0, 1]. Malformed inputs (shape, dtype) raise ``ValueError`` naming the
argument; they are programming errors, not robot states.

Defaults are the Franka Panda's datasheet limits (:data:`assistron.robot_specs.PANDA`; any arm's
with :meth:`SafetyConfig.for_robot`). The velocity limits are scaled by
``velocity_scale = 0.5`` for assistive use: a robot next to a person with motor impairments
should not move at the arm's maximum speed, and a joystick user cannot react to it; at 15 Hz half
speed is still ~0.07-0.09 rad per step. Acceleration limits are used at ``acceleration_scale=1``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from assistron.interfaces import RobotSpec
from assistron.robot_specs import PANDA

__all__ = [
    "SafeCommand",
    "SafetyConfig",
    "SafetyFilter",
    "Violation",
    "braking_velocity",
    "clip_acceleration",
    "clip_velocity_uniform",
    "position_velocity_bounds",
]



def _vec(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of one robot. Vectors have length ``dof``; the command has ``dof + 1`` entries.

    The workspace box bounds the TCP in the robot base frame (metres). The default is a generous
    table-top box for a Panda on a table (z = 0 at the base): set it per cell.
    """

    velocity_limits: tuple[float, ...] = PANDA.velocity_limits
    velocity_scale: float = 0.5
    acceleration_limits: tuple[float, ...] = PANDA.acceleration_limits
    acceleration_scale: float = 1.0
    position_lower: tuple[float, ...] = PANDA.position_lower
    position_upper: tuple[float, ...] = PANDA.position_upper
    position_margin: float = 0.05
    workspace_lower: tuple[float, float, float] = PANDA.workspace_lower
    workspace_upper: tuple[float, float, float] = PANDA.workspace_upper
    dt: float = 1.0 / 15.0
    watchdog_periods: float = 2.0

    def __post_init__(self) -> None:
        vel = _vec("velocity_limits", self.velocity_limits)
        acc = _vec("acceleration_limits", self.acceleration_limits)
        lo = _vec("position_lower", self.position_lower)
        hi = _vec("position_upper", self.position_upper)
        n = vel.size
        for name, arr in (
            ("acceleration_limits", acc),
            ("position_lower", lo),
            ("position_upper", hi),
        ):
            if arr.size != n:
                raise ValueError(f"{name} must have {n} entries (dof), got {arr.size}")
        if n == 0:
            raise ValueError("velocity_limits must not be empty")
        if not (np.all(np.isfinite(vel)) and np.all(vel > 0)):
            raise ValueError("velocity_limits must be finite and > 0")
        if not (np.all(np.isfinite(acc)) and np.all(acc > 0)):
            raise ValueError("acceleration_limits must be finite and > 0")
        if not (0 < self.velocity_scale <= 1):
            raise ValueError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        if not (0 < self.acceleration_scale <= 1):
            raise ValueError(f"acceleration_scale must be in (0, 1], got {self.acceleration_scale}")
        if not (math.isfinite(self.position_margin) and self.position_margin >= 0):
            raise ValueError(f"position_margin must be >= 0, got {self.position_margin}")
        if not np.all(hi - lo > 2 * self.position_margin):
            raise ValueError("position_upper - position_lower must exceed 2 * position_margin")
        wlo = _vec("workspace_lower", self.workspace_lower)
        whi = _vec("workspace_upper", self.workspace_upper)
        if wlo.size != 3 or whi.size != 3 or not np.all(whi > wlo):
            raise ValueError("workspace_lower/upper must be 3-vectors with lower < upper")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not (self.watchdog_periods > 0):
            raise ValueError(f"watchdog_periods must be > 0, got {self.watchdog_periods}")

    @classmethod
    def for_robot(cls, spec: RobotSpec, **overrides: Any) -> SafetyConfig:
        """The limits of ``spec``'s arm (joint ranges, velocity and acceleration limits, the
        workspace box, the control period), with ``overrides`` (e.g. ``velocity_scale``)."""
        base = cls(
            velocity_limits=spec.velocity_limits, acceleration_limits=spec.acceleration_limits,
            position_lower=spec.position_lower, position_upper=spec.position_upper,
            workspace_lower=spec.workspace_lower, workspace_upper=spec.workspace_upper,
            dt=spec.dt,
        )  # fmt: skip
        return replace(base, **overrides) if overrides else base

    @property
    def dof(self) -> int:
        return len(self.velocity_limits)

    @property
    def vmax(self) -> np.ndarray:
        """Effective velocity limits (rad/s)."""
        return np.asarray(self.velocity_limits, dtype=float) * self.velocity_scale

    @property
    def amax(self) -> np.ndarray:
        """Effective acceleration limits (rad/s^2)."""
        return np.asarray(self.acceleration_limits, dtype=float) * self.acceleration_scale

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.position_lower, dtype=float)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.position_upper, dtype=float)


@dataclass(frozen=True)
class Violation:
    """One rule that changed the command. ``joint`` is 0-based (None: whole command)."""

    # estop | nonfinite | stale | workspace | position | velocity | acceleration | gripper
    # | position_over_acceleration | velocity_over_acceleration
    kind: str
    message: str
    joint: int | None = None


@dataclass(frozen=True)
class SafeCommand:
    """The command to send (``dof`` velocities + gripper) and what was changed."""

    command: np.ndarray
    violations: list[Violation] = field(default_factory=list)
    stopped: bool = False  # zero velocity because of a stop event (e-stop, NaN, watchdog)

    @property
    def velocity(self) -> np.ndarray:
        return self.command[:-1]

    @property
    def gripper(self) -> float:
        return float(self.command[-1])

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def reasons(self) -> list[str]:
        return [v.message for v in self.violations]

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command.tolist(),
            "stopped": self.stopped,
            "violations": [
                {"kind": v.kind, "joint": v.joint, "message": v.message} for v in self.violations
            ],
        }


# --------------------------------------------------------------------------- pure functions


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
) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint velocity interval ``[lo, hi]`` (contains 0) that keeps ``q + qd*dt`` out of the
    margin band and within the braking envelope of both position limits."""
    hi = np.minimum(vmax, braking_velocity(upper - margin - q, amax, dt))
    lo = -np.minimum(vmax, braking_velocity(q - (lower + margin), amax, dt))
    return lo, hi


def _outside_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    return float(np.linalg.norm(np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)))


# --------------------------------------------------------------------------- filter


class SafetyFilter:
    """Stateful filter: e-stop latch, watchdog clock and the last gripper command.

    ``fk`` (optional) maps joint positions ``(dof,)`` to the TCP position ``(3,)``; it is used for
    the workspace check when the caller passes no ``tcp_next``.
    """

    def __init__(
        self,
        config: SafetyConfig | None = None,
        fk: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.config = config or SafetyConfig()
        self.fk = fk
        self._estop_reason: str | None = None
        self._last_fresh: float | None = None
        self._last_gripper: float | None = None

    # ---------------------------------------------------------------- state changes
    def heartbeat(self, now: float) -> None:
        """Record that a fresh command arrived at time ``now`` (seconds)."""
        now = self._time("now", now)
        if not math.isfinite(now):
            raise ValueError(f"now must be finite, got {now}")
        self._last_fresh = now

    def estop(self, reason: str = "e-stop pressed") -> None:
        """Latch the e-stop: zero velocity until :meth:`reset`."""
        self._estop_reason = reason

    def reset(self) -> None:
        """Clear the e-stop latch (a deliberate operator action)."""
        self._estop_reason = None

    @property
    def estopped(self) -> bool:
        return self._estop_reason is not None

    # ---------------------------------------------------------------- validation
    @staticmethod
    def _time(name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
            raise ValueError(f"{name} must be a real number, got {type(value).__name__}")
        return float(value)

    @staticmethod
    def _array(name: str, value: Any, size: int) -> np.ndarray:
        if not isinstance(value, np.ndarray):
            raise ValueError(f"{name} must be a numpy array, got {type(value).__name__}")
        if value.dtype.kind not in "fiu":
            raise ValueError(f"{name} must have a real numeric dtype, got {value.dtype}")
        if value.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {value.shape}")
        return value.astype(float)

    # ---------------------------------------------------------------- main entry
    def filter(
        self,
        command: np.ndarray,
        q: np.ndarray,
        qd_prev: np.ndarray,
        now: float,
        tcp_next: np.ndarray | None = None,
        q_grip: float | None = None,
    ) -> SafeCommand:
        """Return the safe version of ``command`` (``dof`` velocities + gripper).

        ``q``: measured joint positions; ``qd_prev``: the previously *sent* velocity;
        ``now``: current time (s); ``tcp_next``: predicted next TCP position (base frame);
        ``q_grip``: measured gripper state, used to hold the gripper before any command was sent.
        """
        cfg = self.config
        n = cfg.dof
        cmd = self._array("command", command, n + 1)
        q = self._array("q", q, n)
        qd_prev = self._array("qd_prev", qd_prev, n)
        now = self._time("now", now)
        tcp = None if tcp_next is None else self._array("tcp_next", tcp_next, 3)
        if q_grip is not None:
            q_grip = self._time("q_grip", q_grip)

        def hold() -> float:
            if self._last_gripper is not None:
                return self._last_gripper
            if q_grip is not None and math.isfinite(q_grip):
                return min(max(q_grip, 0.0), 1.0)
            return 0.0

        def stop(kind: str, message: str) -> SafeCommand:
            out = np.zeros(n + 1)
            out[-1] = hold()
            self._last_gripper = out[-1]
            return SafeCommand(out, [Violation(kind, message)], stopped=True)

        if self._estop_reason is not None:
            return stop("estop", f"e-stop latched ({self._estop_reason}): zero velocity")
        bad = [
            name
            for name, arr in (
                ("command", cmd),
                ("q", q),
                ("qd_prev", qd_prev),
                ("tcp_next", tcp),
                ("now", np.array([now])),
            )
            if arr is not None and not np.all(np.isfinite(arr))
        ]
        if bad:
            return stop(
                "nonfinite",
                f"non-finite values in {', '.join(bad)}: command rejected, zero velocity",
            )
        period = cfg.watchdog_periods * cfg.dt
        if self._last_fresh is None:
            return stop("stale", "stale command: no fresh command received yet")
        age = now - self._last_fresh
        if age > period * (1 + 1e-9) or age < -1e-9:
            return stop(
                "stale",
                f"stale command: last fresh command {age:.3f} s ago (limit {period:.3f} s)",
            )

        violations: list[Violation] = []
        vmax, amax, dt = cfg.vmax, cfg.amax, cfg.dt
        raw = cmd[:-1]

        # 4. velocity: uniform scaling keeps the direction
        qd, scale = clip_velocity_uniform(raw, vmax)
        if scale < 1.0:
            for i in np.flatnonzero(np.abs(raw) > vmax):
                violations.append(
                    Violation(
                        "velocity",
                        f"joint {i + 1} velocity {raw[i]:.3g} rad/s exceeds limit {vmax[i]:.3g}: "
                        f"command scaled by {scale:.3g} (to {qd[i]:.3g})",
                        int(i),
                    )
                )

        # 5. acceleration relative to the previous command
        before = qd
        qd, ascale = clip_acceleration(qd, qd_prev, amax, dt)
        if ascale < 1.0:
            acc = (before - qd_prev) / dt
            for i in np.flatnonzero(np.abs(acc) > amax * (1 + 1e-12)):
                violations.append(
                    Violation(
                        "acceleration",
                        f"joint {i + 1} acceleration {acc[i]:.3g} rad/s^2 exceeds limit "
                        f"{amax[i]:.3g}: change scaled by {ascale:.3g}",
                        int(i),
                    )
                )
        # velocity wins over acceleration if the previous command was itself too fast
        over = np.abs(qd) > vmax
        if np.any(over):
            for i in np.flatnonzero(over):
                violations.append(
                    Violation(
                        "velocity_over_acceleration",
                        f"joint {i + 1}: previous velocity {qd_prev[i]:.3g} rad/s above limit "
                        f"{vmax[i]:.3g}; velocity limit overrides acceleration limit",
                        int(i),
                    )
                )
            qd = np.clip(qd, -vmax, vmax)

        # 2. joint position limits with margin and braking envelope (per joint)
        plo, phi = position_velocity_bounds(
            q, cfg.lower, cfg.upper, cfg.position_margin, vmax, amax, dt
        )
        clipped = np.clip(qd, plo, phi)
        for i in np.flatnonzero(clipped != qd):
            side = "upper" if qd[i] > phi[i] else "lower"
            violations.append(
                Violation(
                    "position",
                    f"joint {i + 1} at {q[i]:.4f} rad near its {side} limit: velocity "
                    f"{qd[i]:.3g} rad/s limited to {clipped[i]:.3g}",
                    int(i),
                )
            )
            if abs(clipped[i] - qd_prev[i]) > amax[i] * dt * (1 + 1e-9):
                violations.append(
                    Violation(
                        "position_over_acceleration",
                        f"joint {i + 1}: braking for the position limit needs "
                        f"{abs(clipped[i] - qd_prev[i]) / dt:.3g} rad/s^2 > {amax[i]:.3g}; "
                        "position limit overrides acceleration limit",
                        int(i),
                    )
                )
        qd = clipped

        # 3. workspace
        outside = None
        if tcp is not None:
            if np.any(tcp < cfg.workspace_lower) or np.any(tcp > cfg.workspace_upper):
                outside = f"predicted TCP {np.round(tcp, 3).tolist()} outside workspace box"
        elif self.fk is not None:
            wlo = np.asarray(cfg.workspace_lower)
            whi = np.asarray(cfg.workspace_upper)
            nxt = np.asarray(self.fk(q + qd * dt), dtype=float)
            d_next = _outside_distance(nxt, wlo, whi)
            if not math.isfinite(d_next):
                outside = "forward kinematics returned non-finite TCP"
            elif d_next > 0.0:
                d_now = _outside_distance(np.asarray(self.fk(q), dtype=float), wlo, whi)
                if not d_next < d_now:
                    outside = f"predicted TCP {np.round(nxt, 3).tolist()} outside workspace box"
                else:
                    violations.append(
                        Violation(
                            "workspace",
                            f"TCP outside workspace box by {d_now:.3f} m: motion back toward it "
                            "allowed",
                        )
                    )
        if outside is not None:
            violations.append(Violation("workspace", f"{outside}: zero velocity"))
            qd = np.zeros(n)

        # gripper
        grip = float(cmd[-1])
        safe_grip = min(max(grip, 0.0), 1.0)
        if safe_grip != grip:
            violations.append(
                Violation("gripper", f"gripper command {grip:.3g} clipped to {safe_grip:.3g}")
            )
        self._last_gripper = safe_grip
        return SafeCommand(np.concatenate([qd, [safe_grip]]), violations)
