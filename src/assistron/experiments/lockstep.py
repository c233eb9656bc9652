"""Episodes in lockstep: one worker steps several episodes and batches their model calls.

A worker runs a *group* of episodes (different users and scenes, any methods) together: each runs
the harness's own episode loop (:func:`assistron.experiments.harness.run_episode`) in its own
thread, with its own env, simulated user, arbiter and safety filter; the policy and detector it
holds are stand-ins that forward the call. One episode runs at a time (a baton) until it needs a
model, then parks its request; when every live episode is parked or done, the worker makes one
batched detector call, lets those episodes run on, then one batched policy call
(:func:`assistron.policies.batch.plan_many`), in a fixed order. A simulated delay
(:class:`~assistron.control.execution.SimulatedPlanner`) works alike; a wall-time planner thread is
refused. An episode's result is a function of its spec, its group (:func:`groups`) and the models;
why batching changes only float rounding: ``docs/decisions.md``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from assistron.core.interfaces import ChunkRequest
from assistron.errors import ConfigError
from assistron.experiments.harness import EpisodeResult, EpisodeSpec, Observer, run_episode
from assistron.policies.batch import observation_keys, plan_many

__all__ = ["groups", "run_lockstep"]


def groups(specs: Sequence[EpisodeSpec], size: int) -> list[list[EpisodeSpec]]:
    """``specs`` cut into consecutive groups of at most ``size`` (the last ones balanced: no
    group has two more episodes than another)."""
    if size < 1:
        raise ConfigError(f"the lockstep group size must be >= 1; got {size}")
    n = len(specs)
    count = -(-n // size) if n else 0
    out, start = [], 0
    for g in range(count):
        end = start + (n - start) // (count - g) + (1 if (n - start) % (count - g) else 0)
        out.append(list(specs[start:end]))
        start = end
    return out


@dataclass
class _Call:
    """A parked request for ``model``: ``kind`` ``"plan"`` (a ChunkRequest) or ``"detect"``
    (the wrist image and whether the gripper is open)."""

    kind: str
    model: Any
    payload: Any


class _Raised:
    """An exception to re-raise in the episode that made the call."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


@dataclass(eq=False)
class _Episode:
    """One episode's thread and its side of the baton."""

    index: int
    spec: EpisodeSpec
    back: threading.Semaphore
    go: threading.Semaphore = field(default_factory=lambda: threading.Semaphore(0))
    call: _Call | None = None
    answer: Any = None
    finished: bool = False
    result: EpisodeResult | None = None
    error: BaseException | None = None
    thread: threading.Thread | None = None
    loop: Any = None  # the episode's loop, once built (for the ticks it ran)

    def ask(self, kind: str, model: Any, payload: Any) -> Any:
        """Park a request, hand the baton back, and wait for the answer (in this thread)."""
        self.call = _Call(kind, model, payload)
        self.back.release()
        self.go.acquire()
        answer, self.answer = self.answer, None
        if isinstance(answer, _Raised):
            raise answer.exc
        return answer

    def main(self, body: Callable[[_Episode], EpisodeResult]) -> None:
        self.go.acquire()
        try:
            self.result = body(self)
        except BaseException as exc:  # the worker reports it for this episode
            self.error = exc
        finally:
            self.finished = True
            self.back.release()


class LockstepPolicy:
    """Stands in for the policy in one episode's loop: ``plan`` reads the observation keys the
    policy reads (rendering its cameras here, in the episode's thread) and parks the request.
    Everything else (``layout``, flags) is the real policy's."""

    def __init__(self, policy: Any, episode: _Episode) -> None:
        self._policy, self._episode = policy, episode
        self._keys = observation_keys(policy)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)

    def plan(self, request: ChunkRequest) -> np.ndarray:
        obs = request.observation
        keys = self._keys if self._keys is not None else tuple(obs)
        read = {k: np.array(obs[k], copy=True) for k in keys if k in obs}
        request = _with_observation(request, read)
        return self._episode.ask("plan", self._policy, request)


class LockstepDetector:
    """Stands in for the interaction detector: ``predict`` parks the (already read) wrist image
    and the gripper state."""

    def __init__(self, detector: Any, episode: _Episode) -> None:
        self._detector, self._episode = detector, episode

    def __getattr__(self, name: str) -> Any:
        return getattr(self._detector, name)

    def predict(self, wrist_image: Any, gripper_open: bool) -> float:
        payload = (np.asarray(wrist_image), bool(gripper_open))
        return float(self._episode.ask("detect", self._detector, payload))


def _with_observation(request: ChunkRequest, observation: dict[str, Any]) -> ChunkRequest:
    from dataclasses import replace

    return replace(request, observation=observation)


def _attach(episode: _Episode) -> Callable[[Any], None]:
    """The harness hook that swaps the loop's models for the lockstep stand-ins."""

    def attach(system: Any) -> None:
        loop = episode.loop = system.loop
        if loop.policy is not None:
            if loop.config.execution == "async" and loop.config.simulated_delay is None:
                raise ConfigError(
                    "lockstep needs a simulated delay with asynchronous execution (a planner "
                    "thread would call the policy outside the episode's turn)"
                )
            loop.policy = LockstepPolicy(loop.policy, episode)
        if loop.detector is not None:
            loop.detector = LockstepDetector(loop.detector, episode)

    return attach


def run_lockstep(
    specs: Sequence[EpisodeSpec],
    models: Any,
    keep_chunks: bool = False,
    observers: Sequence[Observer | None] | None = None,
    stats: dict[str, list[int]] | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[EpisodeResult | BaseException]:
    """Run ``specs`` together (module docstring); each episode's result, or the exception it
    raised, in order. ``observers``: one harness observer per episode (or None). ``stats``
    (optional): gets the size of every batched call, ``{"plan": [...], "detect": [...]}``.
    ``progress`` (optional): called after every round with the ticks the group has run."""
    back = threading.Semaphore(0)
    episodes = [_Episode(i, s, back) for i, s in enumerate(specs)]
    watchers = list(observers) if observers is not None else [None] * len(specs)

    def body_for(observer: Observer | None) -> Callable[[_Episode], EpisodeResult]:
        def body(ep: _Episode) -> EpisodeResult:
            return run_episode(ep.spec, models, keep_chunks, observer, attach=_attach(ep))

        return body

    for ep, observer in zip(episodes, watchers, strict=True):
        ep.thread = threading.Thread(
            target=ep.main, args=(body_for(observer),), name=f"lockstep-{ep.index}", daemon=True
        )
        ep.thread.start()
    live = list(episodes)
    while live:
        # each episode not waiting for an answer runs until it parks a request or finishes
        _resume([ep for ep in live if ep.call is None], back)
        # the detector's answers first: an episode that asked for p_it may go on to ask for a
        # chunk in the same tick, and that plan then joins this round's batch
        asked = [ep for ep in live if not ep.finished and _kind(ep) == "detect"]
        _answer(asked, stats)
        _resume(asked, back)
        live = [ep for ep in live if not ep.finished]
        _answer([ep for ep in live if _kind(ep) == "plan"], stats)
        if progress is not None:
            progress(sum(ep.loop.ticks for ep in episodes if ep.loop is not None))
    for ep in episodes:
        assert ep.thread is not None
        ep.thread.join()
    return [ep.result if ep.error is None else ep.error for ep in episodes]  # type: ignore[misc]


def _resume(episodes: list[_Episode], back: threading.Semaphore) -> None:
    """Let each episode run, one after the other, until it parks its next request (or ends)."""
    for ep in episodes:
        ep.go.release()
        back.acquire()


def _kind(ep: _Episode) -> str | None:
    return None if ep.call is None else ep.call.kind


def _answer(live: list[_Episode], stats: dict[str, list[int]] | None = None) -> None:
    """One batched call per model (and kind) for every parked request of ``live``; each episode
    gets its answer."""
    parked: dict[tuple[str, int], list[_Episode]] = {}
    for ep in live:
        if ep.call is not None:
            parked.setdefault((ep.call.kind, id(ep.call.model)), []).append(ep)
    for (kind, _), eps in sorted(parked.items(), key=lambda kv: kv[0][0]):
        model = eps[0].call.model  # type: ignore[union-attr]
        payloads = [ep.call.payload for ep in eps]  # type: ignore[union-attr]
        answers = _detect_many(model, payloads) if kind == "detect" else plan_many(model, payloads)
        if stats is not None:
            stats.setdefault(kind, []).append(len(payloads))
        for ep, answer in zip(eps, answers, strict=True):
            ep.answer = _Raised(answer) if isinstance(answer, BaseException) else answer
            ep.call = None


def _detect_many(detector: Any, payloads: list[tuple[np.ndarray, bool]]) -> list[Any]:
    """``p_it`` of every parked wrist image in one batched call (each alone if the batch fails,
    so a failure is that episode's)."""
    if len(payloads) > 1 and all(p[0].shape == payloads[0][0].shape for p in payloads):
        try:
            images = np.stack([p[0] for p in payloads])
            opened = np.array([p[1] for p in payloads], dtype=bool)
            return [float(p) for p in np.asarray(detector.predict(images, opened)).reshape(-1)]
        except Exception:  # find the failing one: each gets its own answer
            pass
    out: list[Any] = []
    for image, opened in payloads:
        try:
            out.append(float(detector.predict(image, opened)))
        except Exception as exc:  # the loop reports a failed detector and goes on
            out.append(exc)
    return out
