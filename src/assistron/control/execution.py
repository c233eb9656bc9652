"""Asynchronous execution of action chunks: real-time chunking (RTC) for every policy backend.

The control tick never waits for the planner: it executes the next step of the chunk it has
while planning runs beside it (:class:`ThreadPlanner`: a worker thread, wall time;
:class:`SimulatedPlanner`: the experiments' seeded delay in simulated time), and a new chunk is
spliced in at the step the robot has reached. A request follows at least ``min_execution_steps``
executed steps (``assist_execution_steps`` in ASSIST); the delay ``d`` is the largest of the last
``delay_window`` observed delays; the unexecuted rest of the chunk is the frozen prefix (first
``d`` steps inpainted, :func:`assistron.core.guidance.prefix_weights`), the person's command
placed after ``d``; a chunk planned for a state left by more than ``stale_tolerance`` is discarded
and counted. Mode changes (AUTO <-> ASSIST, VOICE / STOP, a new prompt) invalidate the executing
and the pending chunk at once. Why not LeRobot's own RTC runtime: ``docs/decisions.md``.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from assistron.core.interfaces import ChunkRequest, Mode
from assistron.errors import ConfigError

_log = logging.getLogger(__name__)

__all__ = [
    "AsyncConfig",
    "AsyncStats",
    "DelayEstimator",
    "DelayModel",
    "Planner",
    "SimulatedPlanner",
    "ThreadPlanner",
]


@dataclass(frozen=True)
class AsyncConfig:
    """The schedule of asynchronous execution (module docstring); steps are control periods."""

    min_execution_steps: int = 5
    assist_execution_steps: int = 2
    delay_window: int = 10
    initial_delay: int = 3
    execution_horizon: int | None = None
    stale_tolerance: float = 0.05
    # the planner thread's priority below the control thread, in nice steps (Linux: per
    # thread); 0 by default: a niced planner serves the control tick first beside one busy
    # process, but loses to every other busy process on the machine and can starve (see
    # docs/architecture.md, "Asynchronous execution")
    planner_nice: int = 0

    def __post_init__(self) -> None:
        for name in ("min_execution_steps", "assist_execution_steps", "delay_window"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"AsyncConfig.{name} must be >= 1 step")
        if self.initial_delay < 0:
            raise ConfigError("AsyncConfig.initial_delay must be >= 0 steps")
        if self.execution_horizon is not None and self.execution_horizon < 1:
            raise ConfigError("AsyncConfig.execution_horizon must be >= 1 step (None: the prefix)")
        if not (math.isfinite(self.stale_tolerance) and self.stale_tolerance > 0):
            raise ConfigError("AsyncConfig.stale_tolerance must be a positive angle (rad)")
        if not 0 <= self.planner_nice <= 19:
            raise ConfigError("AsyncConfig.planner_nice must be 0-19 nice steps below the tick")

    def execution_steps(self, mode: Mode) -> int:
        return self.assist_execution_steps if mode is Mode.ASSIST else self.min_execution_steps


class DelayEstimator:
    """``d``: the largest of the last ``window`` observed delays, in steps (``initial`` before
    any), as the authors' deployment estimates it (a pessimistic, robust choice)."""

    def __init__(self, window: int = 10, initial: int = 3) -> None:
        self._seen: deque[int] = deque(maxlen=window)
        self.initial = int(initial)

    def observe(self, steps: int) -> None:
        self._seen.append(max(0, int(steps)))

    def estimate(self) -> int:
        return max(self._seen) if self._seen else self.initial

    @property
    def observed(self) -> list[int]:
        return list(self._seen)


# ----------------------------------------------------------------------------- planners


@dataclass(frozen=True)
class Result:
    """A finished plan: the tag it was submitted with, the chunk (or the exception the policy
    raised) and how long it took (s)."""

    tag: Any
    chunk: np.ndarray | None
    error: BaseException | None
    latency_s: float


class Planner(Protocol):
    """Plans beside the control tick: ``submit`` one request (only when not ``busy``), ``poll``
    each tick for its result (``step``: the tick's index), ``cancel`` drops what is in flight."""

    busy: bool

    def submit(
        self, plan: Callable[[ChunkRequest], np.ndarray], request: ChunkRequest, tag: Any, step: int
    ) -> None: ...

    def poll(self, step: int) -> Result | None: ...

    def cancel(self) -> None: ...

    def close(self) -> None: ...


def lower_thread_priority(steps: int) -> bool:
    """Lower the calling thread's scheduling priority by ``steps`` nice levels (Linux threads
    have their own); False where the OS does not allow it (then nothing changes)."""
    if steps <= 0:
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + steps))
    except (AttributeError, OSError) as exc:  # not Linux, or not permitted
        _log.debug("planner thread priority unchanged: %s", exc)
        return False
    return True


class ThreadPlanner:
    """The plan runs in a worker thread (wall time): torch and a network call release the GIL,
    so the control thread keeps its 15 Hz while a chunk is computed. ``nice``: the worker
    thread runs that much lower in the OS scheduler's priority (Linux: per thread), so that
    where cores are few the control tick is served first and planning takes what is left, as
    a robot's control loop outranks its planner."""

    def __init__(self, nice: int = 0) -> None:
        self.nice = int(nice)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._job: tuple[Any, ...] | None = None
        self._done: Result | None = None
        self._epoch = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="assistron-planner", daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._job is not None or self._done is not None

    def submit(
        self, plan: Callable[[ChunkRequest], np.ndarray], request: ChunkRequest, tag: Any, step: int
    ) -> None:
        with self._wake:
            if self._job is not None or self._done is not None:
                raise RuntimeError("one plan at a time: poll the last one first")
            self._job = (plan, request, tag, self._epoch)
            self._wake.notify()

    def _run(self) -> None:
        import time

        lower_thread_priority(self.nice)
        while True:
            with self._wake:
                while self._job is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                assert self._job is not None  # the wait above ends on a job or on close
                plan, request, tag, epoch = self._job
            start = time.perf_counter()
            chunk, error = None, None
            try:
                chunk = plan(request)
            except BaseException as exc:  # handed to the control thread, which holds the arm
                error = exc
            result = Result(tag, chunk, error, time.perf_counter() - start)
            with self._lock:
                self._job = None
                if epoch == self._epoch:  # not cancelled meanwhile
                    self._done = result

    def poll(self, step: int) -> Result | None:
        with self._lock:
            done, self._done = self._done, None
            return done

    def cancel(self) -> None:
        with self._lock:
            self._epoch += 1
            self._done = None

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()
        self._thread.join(timeout=5.0)


@dataclass(frozen=True)
class DelayModel:
    """The inference delay the experiments simulate, in seconds: a fixed ``median`` (``spread``
    0) or log-normal (``median``, ``spread`` = sigma of the log), drawn from a seeded generator.
    Spec: ``"0.1"`` or ``"lognormal:0.1,0.3"``."""

    median: float = 0.0
    spread: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.median) and self.median >= 0):
            raise ConfigError(f"the simulated delay must be >= 0 s; got {self.median}")
        if not (math.isfinite(self.spread) and self.spread >= 0):
            raise ConfigError(f"the delay spread must be >= 0; got {self.spread}")

    @classmethod
    def parse(cls, text: str | float) -> DelayModel:
        s = str(text).strip()
        try:
            if s.startswith("lognormal:"):
                median, spread = (float(x) for x in s.removeprefix("lognormal:").split(","))
                return cls(median, spread)
            return cls(float(s))
        except ValueError as exc:
            raise ConfigError(
                f"bad delay {text!r}: write seconds (0.1) or lognormal:MEDIAN,SIGMA"
            ) from exc

    def draw(self, rng: np.random.Generator) -> float:
        if self.spread == 0 or self.median == 0:
            return self.median
        return float(self.median * math.exp(self.spread * rng.standard_normal()))

    def __str__(self) -> str:
        if self.spread == 0:
            return f"{self.median:g}"
        return f"lognormal:{self.median:g},{self.spread:g}"


class SimulatedPlanner:
    """The experiments' planner: the chunk is computed at once (deterministically, in the
    control thread), but handed over only after a delay drawn from ``delay`` (simulated time:
    whole control periods, rounded up), as if planning had taken that long."""

    def __init__(self, delay: DelayModel, dt: float, seed: int = 0) -> None:
        self.delay, self.dt = delay, dt
        self._rng = np.random.default_rng(seed)
        self._held: tuple[Result, int] | None = None

    @property
    def busy(self) -> bool:
        return self._held is not None

    def submit(
        self, plan: Callable[[ChunkRequest], np.ndarray], request: ChunkRequest, tag: Any, step: int
    ) -> None:
        seconds = self.delay.draw(self._rng)
        chunk, error = None, None
        try:
            chunk = plan(request)
        except Exception as exc:  # delivered with the delay, like a real failure
            error = exc
        ready = step + math.ceil(seconds / self.dt - 1e-9)
        self._held = (Result(tag, chunk, error, seconds), ready)

    def poll(self, step: int) -> Result | None:
        if self._held is None or step < self._held[1]:
            return None
        result, self._held = self._held[0], None
        return result

    def cancel(self) -> None:
        self._held = None

    def close(self) -> None:
        self._held = None


# ----------------------------------------------------------------------------- bookkeeping


@dataclass
class AsyncStats:
    """What asynchronous execution did in an episode (``SharedAutonomyLoop.async_stats``)."""

    requests: int = 0
    accepted: int = 0
    discarded_stale: int = 0
    discarded_late: int = 0
    invalidated: int = 0
    starved_ticks: int = 0
    delays: list[int] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    jumps: list[float] = field(default_factory=list)
    prefix_errors: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        def med(xs: Sequence[float]) -> float | None:
            return float(np.median(xs)) if xs else None

        return {
            "requests": self.requests,
            "accepted": self.accepted,
            "discarded_stale": self.discarded_stale,
            "discarded_late": self.discarded_late,
            "invalidated": self.invalidated,
            "starved_ticks": self.starved_ticks,
            "delay_steps_median": med(self.delays),
            "latency_s_median": med(self.latencies_s),
            "jump_median": med(self.jumps),
            "prefix_error_median": med(self.prefix_errors),
        }


@dataclass(frozen=True)
class Tag:
    """What a request was made for: the execution generation (bumped by every invalidation),
    the mode and prompt, the tick it was submitted at, the joints then, and its prefix."""

    generation: int
    mode: Mode
    prompt: str
    step: int
    q: np.ndarray
    prefix: np.ndarray | None


def expected_joints(tag: Tag, elapsed: int, dt: float) -> np.ndarray:
    """Where the planner assumed the robot would be ``elapsed`` steps after the request: the
    joints then, moved by the prefix it was told would execute (still, without one)."""
    q = np.asarray(tag.q, dtype=np.float64)
    if tag.prefix is None or elapsed <= 0:
        return q
    steps = tag.prefix[: min(elapsed, len(tag.prefix)), : len(q)]
    return q + steps.sum(axis=0) * dt


def materialize(observation: Mapping[str, Any], keys: Any = None) -> dict[str, Any]:
    """The observation as plain arrays, read now (a simulated camera renders on first access,
    in this thread's GL context; the planner thread must not render). ``keys``: only those
    (what the policy reads, so no camera it does not read is rendered); None: every key."""
    names = list(observation) if keys is None else [k for k in keys if k in observation]
    return {k: np.array(observation[k], copy=True) for k in names}


Submit = Callable[[np.ndarray | None, int], tuple[Callable[[ChunkRequest], Any], ChunkRequest]]
"""``submit(prefix, delay) -> (plan, request)``: how the loop builds a request."""


class AsyncChunks:
    """The executing chunk, its cursor and the hand-over of new ones (module docstring): one
    :meth:`step` per control tick returns the action to execute, or None while there is none
    yet (after an invalidation, until the first chunk arrives: the loop holds the arm)."""

    def __init__(self, config: AsyncConfig, planner: Planner, dt: float) -> None:
        self.config, self.planner, self.dt = config, planner, dt
        self.estimator = DelayEstimator(config.delay_window, config.initial_delay)
        self.stats = AsyncStats()
        self.generation = 0
        self.chunk: np.ndarray | None = None
        self._cursor = self._offset = 0
        self._for: tuple[Mode, str] | None = None
        self._pending: Tag | None = None
        self._last: np.ndarray | None = None

    def invalidate(self) -> None:
        """Drop the executing and the pending chunk (a mode change, a hold, a new prompt)."""
        if self.chunk is not None or self._pending is not None:
            self.stats.invalidated += 1
        if self._pending is not None:
            self.planner.cancel()
        self.chunk, self._pending, self._for, self._last = None, None, None, None
        self.generation += 1

    def step(self, mode: Mode, prompt: str, q: np.ndarray, step: int, submit: Submit) -> Any:
        """The action for this tick (None: nothing to execute yet) and whether a new chunk came
        in. ``submit(prefix, delay)`` builds the request and returns ``(plan, request)``."""
        want = (mode, prompt)
        pending = self._pending
        if want != (self._for or want) or (pending and (pending.mode, pending.prompt) != want):
            self.invalidate()
        if self._pending is None and not self.planner.busy and self._due(mode):
            self._request(mode, prompt, q, step, submit)
        replanned = self._receive(mode, prompt, q, step)
        if self.chunk is None or self._cursor >= len(self.chunk):
            self.stats.starved_ticks += 1
            return None, replanned
        action = self.chunk[self._cursor]
        self._cursor += 1
        self._last = action
        return action, replanned

    def _due(self, mode: Mode) -> bool:
        if self.chunk is None:
            return True
        return self._cursor - self._offset >= self.config.execution_steps(mode)

    def _request(self, mode: Mode, prompt: str, q: np.ndarray, step: int, submit: Any) -> None:
        prefix = None if self.chunk is None else self.chunk[self._cursor :]
        if prefix is not None and len(prefix) == 0:
            prefix = None
        delay = 0 if prefix is None else min(self.estimator.estimate(), len(prefix))
        plan, request = submit(prefix, delay)
        tag = Tag(self.generation, mode, prompt, step, np.array(q, dtype=np.float64), prefix)
        self.planner.submit(plan, request, tag, step)
        self._pending = tag
        self.stats.requests += 1

    def _receive(self, mode: Mode, prompt: str, q: np.ndarray, step: int) -> bool:
        result = self.planner.poll(step)
        if result is None:
            return False
        self._pending = None
        tag = result.tag
        if tag.generation != self.generation:
            return False  # planned for an invalidated execution
        if result.error is not None:
            raise result.error
        elapsed = step - tag.step
        self.estimator.observe(elapsed)
        self.stats.delays.append(elapsed)
        self.stats.latencies_s.append(result.latency_s)
        return self._splice(result.chunk, tag, elapsed, q, mode, prompt)

    def _splice(
        self, chunk: Any, tag: Tag, elapsed: int, q: np.ndarray, mode: Mode, prompt: str
    ) -> bool:
        if elapsed >= len(chunk):
            self.stats.discarded_late += 1
            return False
        left = float(np.max(np.abs(np.asarray(q) - expected_joints(tag, elapsed, self.dt))))
        if left > self.config.stale_tolerance:
            self.stats.discarded_stale += 1
            _log.debug("chunk discarded: the robot left its state by %.3f rad", left)
            return False
        dof = len(q)
        if tag.prefix is not None and elapsed > 0:
            k = min(elapsed, len(tag.prefix))
            self.stats.prefix_errors.append(float(np.abs(chunk[:k] - tag.prefix[:k]).max()))
        if self._last is not None:
            jump = np.linalg.norm(chunk[elapsed, :dof] - self._last[:dof])
            self.stats.jumps.append(float(jump))
        self.chunk, self._cursor, self._offset, self._for = chunk, elapsed, elapsed, (mode, prompt)
        self.stats.accepted += 1
        return True

    def close(self) -> None:
        self.planner.close()
