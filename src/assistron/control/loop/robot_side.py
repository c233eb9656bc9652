"""The robot side of :class:`~assistron.control.loop.core.SharedAutonomyLoop` while the loop is
late: periods the simulated robot runs on the last command (the watchdog stops it), or a real arm's
clock that went on alone. A mixin: it reads and sets the loop's state."""

from __future__ import annotations

import math

import numpy as np

from assistron.control.loop.types import StepRecord, TickDecision
from assistron.core.interfaces import Mode


class RobotSide:
    """:meth:`coast` and :meth:`skip` (``RealtimeRunner`` calls them), and the synchronous
    tick's simulated planning stall (it uses the loop's ``_actuate``, safety filter, clock and
    chunk state)."""

    def _stall_for_planning(self) -> bool:
        """Synchronous execution with a simulated delay: the tick that planned took that long,
        so the robot side coasts before the chunk's first step is sent (the watchdog stops the
        arm after 2 periods); the chunk is kept. False when the episode ended meanwhile."""
        assert self._sync_delay is not None
        seconds = self._sync_delay.draw(self._delay_rng)
        periods = math.ceil(seconds * self.config.control_hz - 1e-9)
        self.coast(periods, "planning (simulated delay)", keep_chunk=True)
        return not self.done

    def coast(self, periods: int, why: str, keep_chunk: bool = False) -> list[StepRecord]:
        """Step the robot ``periods`` control periods with no new command, as the robot side
        does while the loop is late: the last command passes the safety filter without a
        heartbeat, so the watchdog stops the arm after ``watchdog_periods`` (a stand-in for a
        real robot's own watchdog; :class:`assistron.assembly.realtime.RealtimeRunner` calls it)."""
        out = []
        for _ in range(periods):
            if self.done or self.obs is None:
                break
            now, events = self._time, [f"robot side: {why}, no fresh command"]
            q = np.asarray(self.obs["joint_position"], dtype=np.float64).reshape(-1)
            last = np.concatenate([self._qd_prev, [self._gripper_cmd]])  # (dof + 1,)
            safe = self.safety.filter(last, q, self._qd_prev, now, q_target=self._q_target)
            mode = self.records[-1].mode if self.records else Mode.AUTO
            tick = TickDecision(last, mode, f"robot side holds ({why})", fresh=False)
            out.append(self._actuate(now, tick, None, safe, events))
            if keep_chunk:
                continue
            self._chunk = None  # the chunk's schedule is gone: re-plan from the new state
            if self._async is not None:
                self._async.invalidate()
        return out

    def skip(self, periods: int) -> None:
        """Advance the loop's clock by ``periods`` control periods without a command: a real arm
        went on on its own clock while a tick overran (its own watchdog acted): the executing
        chunk's schedule is gone."""
        self._time += periods * self.dt
        self._chunk = None
        if self._async is not None:
            self._async.invalidate()
