""":class:`SafetyFilter`: the filter's state (e-stop latch, watchdog clock, last gripper) and
the chain of :mod:`~assistron.control.safety.rules` it applies to every command."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from assistron.control.safety.config import SafeCommand, SafetyConfig, Violation
from assistron.control.safety.rules import FilterInput, Rule, rules_for


class SafetyFilter:
    """Stateful filter: e-stop latch, watchdog clock and the last gripper command.

    ``fk`` (optional) maps joint positions ``(dof,)`` to the TCP position ``(3,)``; it is used for
    the workspace check when the caller passes no ``tcp_next``. The rules are
    :func:`~assistron.control.safety.rules.rules_for` ``(config, fk)``, rebuilt when either changes.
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
        self._rules: tuple[Rule, ...] = ()
        self._rules_of: tuple[SafetyConfig, Callable[[np.ndarray], np.ndarray] | None] | None = None

    @property
    def rules(self) -> tuple[Rule, ...]:
        """The rules applied in order (:data:`~assistron.control.safety.rules.RULE_ORDER`)."""
        of = self._rules_of
        if of is None or of[0] is not self.config or of[1] is not self.fk:
            self._rules = rules_for(self.config, self.fk)
            self._rules_of = (self.config, self.fk)
        return self._rules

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

    def _held_gripper(self, q_grip: float | None) -> float:
        """What a stop keeps: the last gripper sent, else the measured one in [0, 1], else 0."""
        if self._last_gripper is not None:
            return self._last_gripper
        if q_grip is not None and math.isfinite(q_grip):
            return min(max(q_grip, 0.0), 1.0)
        return 0.0

    # ---------------------------------------------------------------- main entry
    def filter(
        self,
        command: np.ndarray,
        q: np.ndarray,
        qd_prev: np.ndarray,
        now: float,
        tcp_next: np.ndarray | None = None,
        q_grip: float | None = None,
        q_target: np.ndarray | None = None,
        hold: str | None = None,
    ) -> SafeCommand:
        """Return the safe version of ``command`` (``dof`` velocities + gripper).

        ``q``: measured joint positions; ``qd_prev``: the previously *sent* velocity;
        ``now``: current time (s); ``tcp_next``: predicted next TCP position (base frame);
        ``q_grip``: measured gripper state, used to hold the gripper before any command was sent;
        ``q_target``: the arm's position-servo target where it leads ``q``
        (:attr:`assistron.core.interfaces.RobotStep.position_target`); ``hold``: a reason to stop
        this call (zero velocity at once, not latched).
        """
        n = self.config.dof
        cmd = self._array("command", command, n + 1)
        state = FilterInput(
            q=self._array("q", q, n),
            qd_prev=self._array("qd_prev", qd_prev, n),
            now=self._time("now", now),
            tcp_next=None if tcp_next is None else self._array("tcp_next", tcp_next, 3),
            q_target=None if q_target is None else self._array("q_target", q_target, n),
            estop_reason=self._estop_reason,
            last_fresh=self._last_fresh,
            held_gripper=self._held_gripper(
                None if q_grip is None else self._time("q_grip", q_grip)
            ),
            hold_reason=None if hold is None else str(hold),
        )
        violations: list[Violation] = []
        stopped = False
        for rule in self.rules:
            cmd, found, stopped = rule.apply(cmd, state)
            violations.extend(found)
            if stopped:
                break
        self._last_gripper = float(cmd[-1])
        return SafeCommand(cmd, violations, stopped=stopped)
