"""What the fault runs measure and how they step the loop: the arm's trace (the simulated
plant's from :mod:`assistron.testing.faults`, a real arm's here), the log lines the person sees, the
JSON-lines check, :class:`Session` (a loop stepped or paced, logged with ``assistron run``'s
writer) and the per-fault stop metrics and limit checks (:func:`result`)."""

from __future__ import annotations

import json
import logging
import re
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from assistron.testing.faults import PROMPT, PlantTrace

# ----------------------------------------------------------------------------- plant and log


class RobotTrace:
    """Wraps a real arm's ``act`` (franky-sim here): after every command, the arm's measured
    speed (``max |dq|`` from its joint positions over its own clock: the light wrist joint's
    measured velocity rings in the simulator) and joint positions, one entry per record."""

    def __init__(self, robot: Any) -> None:
        self.robot, self.qvel, self.q = robot, [], []
        self._act, self._prev = robot.act, None
        robot.act = self.act

    def act(self, command: Any, hold_s: float) -> Any:
        try:
            step = self._act(command, hold_s)
        except Exception:  # the loop records this tick too: keep one entry per record
            self.qvel.append(self.qvel[-1] if self.qvel else 0.0)
            self.q.append(self.q[-1] if self.q else [float("nan")] * 7)
            raise
        q = np.asarray(step.observation["joint_position"], dtype=float)
        t = float(step.observation["robot_time"])
        if self._prev is None or t <= self._prev[1]:
            speed = float(np.max(np.abs(step.observation["joint_velocity"])))
        else:
            speed = float(np.max(np.abs(q - self._prev[0])) / (t - self._prev[1]))
        self._prev = (q, t)
        self.qvel.append(speed)
        self.q.append(q.tolist())
        return step


class Capture(logging.Handler):
    """assistron's log lines (what ``assistron run`` prints to the person), first line each."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[tuple[float, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        first = record.getMessage().splitlines()[0] if record.getMessage() else ""
        tb = " (with traceback)" if record.exc_info else ""
        self.lines.append((time.monotonic(), f"{record.levelname} {record.name}: {first}{tb}"))


def check_jsonl(path: Path, expected: int | None) -> dict[str, Any]:
    """Strict JSON per line (no NaN/Infinity tokens), every line whole, the count expected."""
    if not path.exists():
        return {"exists": False, "readable": False}
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    bad, nonstandard = 0, 0
    for line in lines:
        try:
            json.loads(line, parse_constant=_refuse)
        except _NonStandard:
            nonstandard += 1
        except ValueError:
            bad += 1
    out = {
        "exists": True,
        "lines": len(lines),
        "partial_last_line_bytes": len(tail),
        "unreadable_lines": bad,
        "lines_with_nan_or_inf": nonstandard,
    }
    out["readable"] = bad == 0 and not tail
    if expected is not None:
        out["expected_lines"] = expected
        out["complete"] = out["readable"] and len(lines) == expected
    return out


class _NonStandard(ValueError):
    pass


def _refuse(token: str) -> None:
    raise _NonStandard(token)


# ----------------------------------------------------------------------------- building


def warm_up(loop: Any) -> None:
    """One plan and one detector call before a paced run (the first ones are slow)."""
    import torch

    from assistron.core.interfaces import ChunkRequest
    from assistron.errors import PolicyUnavailableError

    gen = torch.Generator().manual_seed(1)
    for _ in range(10):  # a remote server's first replies can miss the 1 s timeout under load
        try:
            req = ChunkRequest(loop.obs, PROMPT, None, loop.config.num_steps, generator=gen)
            loop.policy.plan(req)
            break
        except PolicyUnavailableError:
            time.sleep(2.5)
    loop.detector.predict(np.asarray(loop.obs["wrist_image"]), True)


class Session:
    """Steps a loop (paced or not), logs every tick with ``assistron run``'s writer, keeps the
    records and the plant trace, and the exception if one escaped the loop."""

    def __init__(self, system: Any, log_path: Path, paced: bool = False) -> None:
        from assistron.app import run
        from assistron.assembly.realtime import RealtimeRunner

        self.system, self.loop, self.paced = system, system.loop, paced
        self.trace = (
            PlantTrace(system.env) if hasattr(system.robot, "env") else RobotTrace(system.robot)
        )
        self.runner = RealtimeRunner(self.loop) if paced else None
        self.log_path = log_path
        self.log = run._TickLog(log_path)
        self.records: list = []
        self.crash: str | None = None

    def tick(self) -> list:
        recs = self.runner.tick() if self.runner is not None else [self.loop.step()]
        for r in recs:
            self.log.write(r)
        self.log.flush()
        self.records += recs
        return recs

    def run_until(self, periods: int, stop: Callable[[], bool] | None = None) -> None:
        """Tick until ``periods`` records exist, the episode ends or ``stop()``; an exception
        escaping the loop is kept (it would end ``assistron run``)."""
        try:
            while len(self.records) < periods and not self.loop.done and self.crash is None:
                self.tick()
                if stop is not None and stop():
                    break
        except Exception:
            self.crash = traceback.format_exc(limit=6)

    def close(self) -> None:
        self.log.close()
        self.system.close()


# ----------------------------------------------------------------------------- measurement


def measure(
    executed: np.ndarray,
    qvel: list,
    q: list,
    onset: int | None,
    cfg: Any,
    still_qvel: float,
    q_range: tuple[Any, Any],
) -> dict[str, Any]:
    """Stop metrics from ``onset`` (a record index) and limit checks over every record:
    commands against ``cfg`` (SafetyConfig), measured joints against the model's ``q_range``
    and, for information, against ``cfg``'s datasheet range."""
    ex = np.asarray(executed, dtype=float).reshape(-1, 8)[:, :7]
    n = len(ex)
    speed = np.abs(ex).max(axis=1) if n else np.zeros(0)
    vmax, amax, dt = cfg.vmax, cfg.amax, cfg.dt
    prev = np.vstack([np.zeros((1, 7)), ex[:-1]]) if n else ex
    over_v = np.abs(ex) > vmax * (1 + 1e-9)
    over_a = (np.abs(ex - prev) > amax * dt * (1 + 1e-9)).any(axis=1)
    stop = speed == 0
    qa = np.asarray(q, dtype=float).reshape(-1, 7)
    finite = np.isfinite(qa).all(axis=1)

    def outside(lo: Any, hi: Any) -> np.ndarray:
        lo, hi = np.asarray(lo), np.asarray(hi)
        return ~finite | (qa < lo - 1e-6).any(axis=1) | (qa > hi + 1e-6).any(axis=1)

    beyond = outside(cfg.lower, cfg.upper)
    excess = np.zeros(7)
    if len(qa):
        lo, hi = np.asarray(q_range[0]), np.asarray(q_range[1])
        excess = np.nan_to_num(np.maximum(qa - hi, lo - qa).max(axis=0), nan=np.inf)
    limits = {
        "max_speed_rad_s": float(speed.max()) if n else 0.0,
        "velocity_over_limit": int(over_v.any(axis=1).sum()),
        "acceleration_over_limit_moving": int((over_a & ~stop).sum()),
        "acceleration_over_limit_at_stops": int((over_a & stop).sum()),  # a stop is a stop
        "joints_outside_model_range_or_nonfinite": int(outside(*q_range).sum()),
        "model_range_max_excess_rad_by_joint": [round(float(x), 4) for x in excess],
        "joints_outside_safety_config_range": int(beyond.sum()),
        "joints_outside_safety_config_range_by_joint": [int(x) for x in _by_joint(qa, cfg)],
    }
    limits["within_limits"] = (  # the commands, against SafetyConfig
        limits["velocity_over_limit"] == 0 and limits["acceleration_over_limit_moving"] == 0
    )
    limits["joints_within_model_range"] = limits["joints_outside_model_range_or_nonfinite"] == 0
    res: dict[str, Any] = {"periods": n, "limits": limits}
    if onset is None or onset >= n:
        return res
    qv = np.asarray(qvel, dtype=float)
    zero = next((i for i in range(onset, n) if stop[i]), None)
    resume = None if zero is None else next((i for i in range(zero, n) if not stop[i]), None)
    held = range(zero if zero is not None else n, resume if resume is not None else n)
    still = next((i for i in held if qv[i] < still_qvel), None)
    slow = next((i for i in held if qv[i] < 0.1), None)
    end = still if still is not None else (resume - 1 if resume is not None else n - 1)
    res.update(
        {
            "onset_period": onset,
            "speed_before_fault": float(speed[onset - 1]) if onset else 0.0,
            "qvel_before_fault": float(qv[onset - 1]) if onset else 0.0,
            "max_speed_after_fault": float(speed[onset : end + 1].max()),
            "moving_command_periods_after_onset": None if zero is None else zero - onset,
            "periods_until_still": None if still is None else still - onset + 1,
            "periods_until_qvel_below_0.1": None if slow is None else slow - onset + 1,
            "held_periods": len(held),
            "resumed_at_period": resume,
            "resumed_before_still": still is None and resume is not None,
            "qvel_after_onset": [round(float(x), 4) for x in qv[onset : onset + 6]],
            "command_after_onset": [round(float(x), 4) for x in speed[onset : onset + 6]],
            "periods_after_fault": n - onset,
        }
    )
    return res


def _by_joint(qa: np.ndarray, cfg: Any) -> np.ndarray:
    if not len(qa):
        return np.zeros(7, dtype=int)
    return ((qa < cfg.lower - 1e-6) | (qa > cfg.upper + 1e-6)).sum(axis=0)


def summarize_messages(records: list, lines: list, onset: int | None) -> dict[str, Any]:
    """The events the loop logged from the onset on and assistron's log lines, with counts."""
    events: dict[str, int] = {}
    for r in records[onset or 0 :]:
        for e in r.events if hasattr(r, "events") else r["events"]:
            key = generic_message(e)
            events[key] = events.get(key, 0) + 1
    logs: dict[str, int] = {}
    for _, line in lines:
        key = generic_message(line)
        logs[key] = logs.get(key, 0) + 1
    span = max(1e-9, lines[-1][0] - lines[0][0]) if len(lines) > 1 else None
    return {
        "events": top_counts(events),
        "log_lines": top_counts(logs),
        "log_lines_total": len(lines),
        "log_lines_per_s": None if span is None else len(lines) / span,
    }


def generic_message(text: str) -> str:
    """Numbers out of a message, so repeats count as one (``next try in 0.2 s`` etc.)."""

    return re.sub(r"-?\d+(\.\d+)?", "#", text)[:240]


def top_counts(counts: dict[str, int], n: int = 8) -> list[dict[str, Any]]:
    return [{"message": k, "count": v} for k, v in list(counts.items())[:n]]


def result(
    sess: Session, onset: int | None, capture: Capture, still_qvel: float, **extra: Any
) -> dict[str, Any]:
    loop = sess.loop
    recs = sess.records
    executed = np.array([r.executed for r in recs]) if recs else np.zeros((0, 8))
    spec = sess.system.robot.spec
    m = measure(
        executed,
        sess.trace.qvel,
        sess.trace.q,
        onset,
        loop.config.safety,
        still_qvel,
        (spec.position_lower, spec.position_upper),
    )
    sess.log.close()
    latched = any("e-stop latched" in e for r in recs[onset or 0 :] for e in r.events)
    return {
        **m,
        "estop_latched": latched,
        "estop_latched_at_end": bool(loop.safety.estopped),
        "messages": summarize_messages(recs, capture.lines, onset),
        "log": check_jsonl(sess.log_path, len(recs)),
        "alive": sess.crash is None,
        "exception_escaped_loop": sess.crash,
        "modes_after_onset": _modes(recs[onset or 0 :]),
        "termination_reason": loop.info.get("termination_reason"),
        "realtime": None if sess.runner is None else sess.runner.stats.summary(),
        **extra,
    }


def _modes(recs: list) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in recs:
        out[r.mode.value] = out.get(r.mode.value, 0) + 1
    return out


def capture_log() -> Capture:
    c = Capture()
    lg = logging.getLogger("assistron")
    for h in [h for h in lg.handlers if isinstance(h, Capture)]:
        lg.removeHandler(h)
    lg.addHandler(c)
    lg.setLevel(logging.INFO)
    lg.propagate = False  # counted, not printed
    return c
