"""Real time: pace the loop to its control clock, count missed deadlines, and stand in for the
robot side while the planner is late.

On a real robot the watchdog runs on the robot side, independently of the planner: the arm's
controller keeps the last command for at most ``SafetyConfig.watchdog_periods`` control periods
and then stops (a franky motion lasts that long). A real arm (``robot.realtime``) needs nothing
more: after an overrun the loop's clock skips the periods the arm went on alone. In simulation
:class:`RealtimeRunner` reproduces the robot side: when one tick of the loop
(a slow or stalled policy, a remote server, a loaded machine) overruns by whole periods, the
simulated robot is stepped for those periods with the last command passed through the same
:class:`~assistron.control.safety.SafetyFilter` *without* a heartbeat, so it holds still after two
of them, and simulated time keeps up with wall time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from assistron.control.loop import SharedAutonomyLoop, StepRecord


@dataclass
class RealtimeStats:
    """What a paced run achieved: ticks, overruns, the robot-side stand-in, tick times."""

    period_s: float
    ticks: int = 0
    missed: int = 0
    coasted: int = 0
    skipped: int = 0
    wall_s: float = 0.0
    tick_ms: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        t = np.asarray(self.tick_ms) if self.tick_ms else np.zeros(1)
        return {
            "ticks": self.ticks,
            "wall_s": self.wall_s,
            "rate_hz": self.ticks / self.wall_s if self.wall_s > 0 else float("nan"),
            "target_hz": 1.0 / self.period_s,
            "missed_deadlines": self.missed,
            "miss_rate": self.missed / max(1, self.ticks),
            "coasted_periods": self.coasted,
            "skipped_periods": self.skipped,
            "tick_ms_p50": float(np.percentile(t, 50)),
            "tick_ms_p99": float(np.percentile(t, 99)),
            "tick_ms_max": float(t.max()),
        }


class RealtimeRunner:
    """Runs ``loop.step()`` once per control period (``fast``: as fast as possible, no
    stand-in). ``clock``/``sleep`` are injectable for tests."""

    def __init__(
        self,
        loop: SharedAutonomyLoop,
        fast: bool = False,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.loop, self.fast, self.clock, self.sleep = loop, fast, clock, sleep
        self.period = loop.dt
        self.stats = RealtimeStats(self.period)
        self._deadline: float | None = None
        self._start: float | None = None

    def tick(self) -> list[StepRecord]:
        """One control tick (plus robot-side periods if it overran); returns the new records."""
        now = self.clock()
        if self._deadline is None:
            self._deadline, self._start = now + self.period, now
        records = [self.loop.step()]
        done = self.clock()
        self.stats.ticks += 1
        self.stats.tick_ms.append(1e3 * (done - now))
        if not self.fast:
            records += self._keep_time(done)
        self.stats.wall_s = self.clock() - self._start
        return records

    def _keep_time(self, done: float) -> list[StepRecord]:
        late = done - self._deadline
        records: list[StepRecord] = []
        if late > 0:
            self.stats.missed += 1
            behind = math.floor(late / self.period)  # whole periods the robot went on without us
            if behind and not self.loop.done and self.loop.robot.realtime:
                self.loop.skip(behind)  # the arm's own watchdog acted; only the clock moves
                self.stats.skipped += behind
            elif behind and not self.loop.done:
                records = self.loop.coast(behind, f"loop {1e3 * late:.0f} ms late")
                self.stats.coasted += len(records)
            self._deadline += (behind + 1) * self.period
        else:
            self.sleep(-late)
            self._deadline += self.period
        return records

    def run(self, max_ticks: int, on_tick: Callable[[StepRecord], None] | None = None) -> None:
        """Tick until the episode ends or ``max_ticks`` control periods have passed."""
        periods = 0
        while periods < max_ticks and not self.loop.done:
            records = self.tick()
            periods += len(records)
            if on_tick is not None:
                for rec in records:
                    on_tick(rec)
