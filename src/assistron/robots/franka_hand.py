"""The Franka Hand of ``--robot franka:HOST``, off the control thread (:class:`FrankaHand`).

Its width is read every ``period_s`` by one thread and the binary open / close command runs on
another; :meth:`FrankaHand.command` only records the wanted state, and the worker runs the newest
one when the running one ends. The last width and the last error (of a read or a command) are
kept. At start the hand is *homed* (``homing``, franky's ``Gripper.homing``) unless the caller
says not to, and its open width is the one the hand reports (``Gripper.max_width``). Why the
threads and the homing: ``docs/decisions.md``.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

__all__ = ["FrankaHand"]

_log = logging.getLogger(__name__)
OPEN_TOLERANCE_M = 0.002
"""A hand this close to its open width is open."""


class FrankaHand:
    """The Franka Hand (see the module docstring). ``options``: anything with ``gripper_speed``
    (m/s) and ``grasp_force`` (N); ``fallback_width``: the open width (m) used when the hand
    reports none (a hand never homed reports 0)."""

    def __init__(
        self,
        gripper: Any,
        options: Any,
        fallback_width: float,
        homing: bool = True,
        period_s: float = 0.05,
    ) -> None:
        self.gripper, self.options, self.period_s = gripper, options, period_s
        if homing:
            gripper.homing()  # blocking: the fingers open fully and measure the travel
        reported = float(gripper.max_width)
        self.open_width = reported if reported > 0 else float(fallback_width)
        if reported <= 0:
            _log.warning(
                "the Franka Hand reports no maximum width (not homed); using %.3f m", fallback_width
            )
        self.width = float(gripper.width)
        self.read_error: str | None = None
        self.command_error: str | None = None
        self._wanted: bool | None = None  # closed?
        self._done: bool | None = None
        self._wake = threading.Condition()
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=fn, name=name, daemon=True)
            for fn, name in ((self._read, "franka-gripper"), (self._run, "franka-gripper-command"))
        ]
        for t in self._threads:
            t.start()

    def command(self, closed: bool) -> None:
        """Ask for the hand closed (a grasp at any width) or open; never blocks."""
        with self._wake:
            self._wanted = closed
            self._wake.notify()

    @property
    def error(self) -> str | None:
        return self.read_error or self.command_error

    def closure(self) -> float:
        """0 open .. 1 closed, from the measured width and the hand's own open width."""
        return min(1.0, max(0.0, 1.0 - self.width / self.open_width))

    def _read(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.width = float(self.gripper.width)
                self.read_error = None
            except Exception as exc:  # a gripper that went away: report, keep the last width
                self.read_error = f"reading the width: {exc}"

    def _run(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._stop.is_set() or self._wanted != self._done)
                if self._stop.is_set():
                    return
                closed = self._done = self._wanted
            try:
                self._execute(bool(closed))
                self.command_error = None
            except Exception as exc:  # reported as a fault: the loop holds the arm
                self.command_error = f"{'grasp' if closed else 'opening'} failed: {exc}"

    def _execute(self, closed: bool) -> None:
        o, width = self.options, self.open_width
        if closed:  # grasp whatever is between the fingers, at any width (False: nothing held)
            self.gripper.grasp(
                0.0, o.gripper_speed, o.grasp_force, epsilon_inner=width, epsilon_outer=width
            )
        elif self.width < width - OPEN_TOLERANCE_M:
            # (an opening of a hand already open is not sent: it does nothing, and franky-sim
            # 1.0.4 can settle such a move before it records the command, never answering it)
            self.gripper.move(width, o.gripper_speed)

    def close(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify()
        for t in self._threads:
            t.join(timeout=1.0)
