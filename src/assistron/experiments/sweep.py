"""Resumable sweeps of episodes, run by a registered executor.

:func:`run_sweep` runs every :class:`~assistron.experiments.harness.EpisodeSpec` whose result
is not on disk yet and returns all results of the folder. Each finished episode is written
atomically as ``OUT/episodes/<key>.json`` the moment it is done; an episode that crashes its
worker (or raises, on Ray) is recorded in ``OUT/failures.json`` and the sweep goes on. Executors,
one per name: ``inline`` (this process), ``local`` (spawned ``concurrent.futures`` workers),
``ray`` (:mod:`assistron.experiments.ray_backend`, imported only when named); a new one is a class
with ``run(todo, job, bar) -> failures`` registered with :func:`register_executor`, ``todo`` a
list of :class:`Group` (episodes run in lockstep, :mod:`assistron.experiments.lockstep`; cut from
the whole spec list, ``lockstep`` at most; ``lockstep=1``: every episode alone). What an episode
records beside its result is an :class:`EpisodeCapture` on the job. Why: ``docs/decisions.md``.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from assistron.assembly.system import Models
from assistron.errors import ConfigError
from assistron.experiments.harness import (
    EpisodeSpec,
    load_results,
    result_path,
    run_episode,
    write_json_atomic,
)
from assistron.util.registry import Registry

_log = logging.getLogger(__name__)


class CaptureRecorder(Protocol):
    """One episode's capture: a :data:`~assistron.experiments.harness.Observer` of its ticks
    that writes what it saw under the sweep's folder."""

    def __call__(self, env: Any, user: Any, loop: Any, t: float) -> None: ...

    def write(self, out_dir: Path) -> None: ...


class EpisodeCapture(Protocol):
    """What each episode of a sweep also records (picklable: it travels to the workers)."""

    def start(self, spec: EpisodeSpec) -> CaptureRecorder:
        """A fresh recorder for the episode ``spec``."""
        ...

    def written(self, out_dir: Path) -> set[str]:
        """The keys of the episodes whose capture is on disk under ``out_dir``."""
        ...


@dataclass(frozen=True)
class SweepJob:
    """What every episode of a sweep shares: the models (or Ray's shipped copies), the results
    folder, how many workers, torch threads per worker, whether to keep ASSIST chunks, and what
    each episode also records (``capture``, None: nothing)."""

    models: Any
    out_dir: Path
    workers: int = 1
    threads: int = 1
    keep_chunks: bool = False
    capture: EpisodeCapture | None = None
    progress: bool = True  # write OUT/progress for the bar (not where OUT is not this disk)
    record: Path | None = None  # also keep each result there (experiments.records)


@dataclass(frozen=True)
class Group:
    """Episodes one worker runs together (in lockstep), in order; ``write``: the keys whose
    results are to be written (the others' are on disk: they run again only so that the rest
    is batched as before)."""

    specs: tuple[EpisodeSpec, ...]
    write: frozenset[str]

    @property
    def keys(self) -> list[str]:
        return [s.key for s in self.specs]

    def alone(self) -> list[Group]:
        """Each episode still to write, in a group of its own."""
        return [Group((s,), frozenset({s.key})) for s in self.specs if s.key in self.write]


def sweep_groups(specs: Sequence[EpisodeSpec], done: set[str], lockstep: int) -> list[Group]:
    """The groups of ``specs`` (:func:`assistron.experiments.lockstep.groups`) with a result
    still missing (``done``: the keys on disk)."""
    from assistron.experiments.lockstep import groups

    out = []
    for g in groups(list(specs), lockstep):
        missing = frozenset(s.key for s in g if s.key not in done)
        if missing:
            out.append(Group(tuple(g), missing))
    return out


class Executor(Protocol):
    """Runs groups of episodes (:func:`worker`) and writes each result with
    :func:`write_result`; returns the failures (``{key: reason}``) it recorded in
    ``failures.json``."""

    def run(self, todo: Sequence[Group], job: SweepJob, bar: Any) -> dict[str, str]: ...


ExecutorFactory = Callable[..., Executor]
_EXECUTORS: Registry[ExecutorFactory] = Registry(
    "sweep backend",
    {"ray": ("assistron.experiments.ray_backend", "one Ray task per episode, docs/experiments.md")},
)


def register_executor(name: str) -> Callable[[ExecutorFactory], ExecutorFactory]:
    """Decorator: ``factory(address=None) -> Executor`` is the executor called ``name``."""
    return _EXECUTORS.register(name)


def executor_names() -> tuple[str, ...]:
    return _EXECUTORS.names()


def executor_help() -> str:
    """The ``--backend`` help, generated from the registered executors."""
    return _EXECUTORS.help_text(default="local")


def make_executor(name: str, address: str | None = None) -> Executor:
    """The executor called ``name``; errors name the choices."""
    return _EXECUTORS.get(name)(address=address)


def store_result(out_dir: Path, record: Path | None, key: str, result: dict[str, Any]) -> None:
    """Episode ``key``'s result into the out folder, and into ``record`` if the sweep keeps
    one (:mod:`assistron.experiments.records`); every executor writes through it."""
    write_json_atomic(result_path(out_dir, key), result)
    if record is not None:
        from assistron.experiments import records

        records.write(record, key, result)


def write_result(job: SweepJob, key: str, result: dict[str, Any]) -> None:
    store_result(job.out_dir, job.record, key, result)


def run_group(group: Group, job: SweepJob, models: Any) -> dict[str, dict[str, Any] | Exception]:
    """The group's episodes in this process (together, or alone for a group of one), with
    ``job.threads`` torch threads; each result to write (its capture written first, so a
    result on disk means its capture is too) or the exception that episode raised."""
    import torch

    from assistron.experiments.lockstep import run_lockstep

    torch.set_num_threads(job.threads)
    recorders = [None if job.capture is None else job.capture.start(s) for s in group.specs]
    if len(group.specs) == 1:
        try:
            spec, rec = group.specs[0], recorders[0]
            outcomes: list[Any] = [run_episode(spec, models, job.keep_chunks, observer=rec)]
        except Exception as exc:
            outcomes = [exc]
    else:
        report = _progress_file(job.out_dir, group) if job.progress else None
        outcomes = run_lockstep(group.specs, models, job.keep_chunks, recorders, progress=report)
    answers: dict[str, dict[str, Any] | Exception] = {}
    for spec, rec, outcome in zip(group.specs, recorders, outcomes, strict=True):
        if spec.key not in group.write:
            continue
        if isinstance(outcome, BaseException):
            if not isinstance(outcome, Exception):  # KeyboardInterrupt, SystemExit
                raise outcome
            answers[spec.key] = outcome
            continue
        if rec is not None:
            rec.write(job.out_dir)
        result = outcome.to_dict()
        if len(group.specs) > 1:  # whom it was batched with (alone: the harness's own result)
            result["execution"]["lockstep"] = group.keys
        answers[spec.key] = result
    return answers


PROGRESS = "progress"
"""``OUT/progress/<group>.json``: the ticks a running group has done (read by the bar)."""


def _progress_file(out_dir: Path, group: Group, every_s: float = 2.0) -> Callable[[int], None]:
    """A lockstep progress callback writing the group's ticks every ``every_s`` seconds."""
    path = Path(out_dir) / PROGRESS / f"{group.keys[0]}.json"
    last = [0.0]

    def report(ticks: int) -> None:
        now = time.monotonic()
        if now - last[0] >= every_s:
            last[0] = now
            write_json_atomic(path, {"ticks": ticks})

    return report


def watch_progress(bar: Any, out_dir: Path, todo: Sequence[Group]) -> Callable[[], None]:
    """Show the simulated minutes the running groups have done beside the episode count
    (a thread reading ``OUT/progress``); returns the function that stops it."""
    import json
    import threading

    hz = 15.0
    total = sum(s.time_limit_s for g in todo for s in g.specs) / 60
    stop = threading.Event()

    def run() -> None:
        while not stop.wait(2.0):
            ticks = 0
            for p in (Path(out_dir) / PROGRESS).glob("*.json"):
                try:
                    ticks += int(json.loads(p.read_text())["ticks"])
                except (OSError, ValueError, KeyError):
                    continue
            bar.set_postfix_str(f"{ticks / hz / 60:.1f} of <= {total:.1f} simulated min")

    thread = threading.Thread(target=run, name="sweep-progress", daemon=True)
    thread.start()

    def close() -> None:
        stop.set()
        thread.join(timeout=5.0)

    return close


def worker(group: Group, job: SweepJob) -> list[str]:
    """One group in this process (a worker's task): run it, write the results of its
    missing episodes; the first exception an episode raised is raised after the others are
    written. Returns the keys written."""
    answers = run_group(group, job, job.models)
    written, errors = [], []
    for key, answer in answers.items():
        if isinstance(answer, Exception):
            errors.append(answer)
            continue
        write_result(job, key, answer)
        written.append(key)
    if errors:
        raise errors[0]
    return written


def _local_only(address: str | None) -> None:
    if address is not None:
        raise ConfigError("--address names a Ray cluster: use it with --backend ray")


@register_executor("inline")
class InlineExecutor:
    """Every episode in this process, in order (faster start-up; a crash ends the sweep)."""

    def __init__(self, address: str | None = None) -> None:
        _local_only(address)

    def run(self, todo: Sequence[Group], job: SweepJob, bar: Any) -> dict[str, str]:
        for group in todo:
            written = worker(group, job)
            if bar:
                bar.update(len(written))
        return {}


@register_executor("local")
class LocalExecutor:
    """Spawned worker processes that survive a worker that dies (segfault, OOM kill).

    A crashed worker breaks the whole pool, and the pool cannot say which episode killed it.
    The episodes not finished yet then run alone, one per fresh single-worker pool, so a crash
    is attributed exactly: that episode is recorded in ``failures.json`` (and missing from the
    results) instead of stopping the sweep."""

    def __init__(self, address: str | None = None) -> None:
        _local_only(address)

    def run(self, todo: Sequence[Group], job: SweepJob, bar: Any) -> dict[str, str]:
        finished = self._batch(list(todo), job, job.workers, bar)
        failures = {}
        left = [g for group in todo for g in group.alone() if g.keys[0] not in finished]
        for group in left:
            if not self._batch([group], job, 1, bar):
                failures[group.keys[0]] = "the worker process died while running this episode"
        if failures:
            write_json_atomic(job.out_dir / "failures.json", failures)
            _log.warning(
                "%d episode(s) crashed their worker; see %s",
                len(failures),
                job.out_dir / "failures.json",
            )
        return failures

    @staticmethod
    def _batch(batch: list[Group], job: SweepJob, n: int, bar: Any) -> set[str]:
        import multiprocessing as mp
        from concurrent.futures.process import BrokenProcessPool

        done: set[str] = set()
        with ProcessPoolExecutor(
            n,
            mp_context=mp.get_context("spawn"),
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            futures = {pool.submit(worker, s, job): s for s in batch}
            for fut in as_completed(futures):
                try:
                    written = fut.result()
                except BrokenProcessPool:
                    continue
                done.update(written)
                if bar:
                    bar.update(len(written))
        return done


def exit_with_parent(parent: int, period_s: float = 2.0) -> None:
    """Worker initializer: end this worker when the sweep that started it is gone (a worker of
    a sweep killed with SIGKILL would otherwise keep running, blocked on a result pipe nobody
    reads, taking CPU from the next measurement)."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _restore(record: Path, out_dir: Path, specs: Sequence[EpisodeSpec], models: Any) -> None:
    """Bring the record's episodes of ``specs`` into ``out_dir`` (each checked against the
    protocol its spec runs now) and note this run in the record."""
    from assistron.experiments import records
    from assistron.experiments.harness import model_names

    by_key = {s.key: s for s in specs}
    names = model_names(models.models if not isinstance(models, Models) else models)

    def expected(key: str) -> dict[str, Any]:
        spec = by_key[key]
        return spec.protocol(spec.system_config(Models()).loop) | names

    n = records.restore(Path(record), out_dir, by_key, expected)
    if n:
        _log.warning("resumed %d episode(s) from the record %s", n, record)
    records.note_run(Path(record), "start")


def run_sweep(
    specs: Sequence[EpisodeSpec],
    models: Any,
    out_dir: Path,
    workers: int = 1,
    keep_chunks: bool = False,
    progress: bool = True,
    in_process: bool = False,
    threads: int = 1,
    backend: str = "local",
    address: str | None = None,
    capture: EpisodeCapture | None = None,
    lockstep: int = 16,
    record: Path | None = None,
) -> list[dict[str, Any]]:
    """Run every spec whose result (and capture) is not on disk yet; return all results of
    ``out_dir``.

    ``backend``: an executor name (module docstring); ``in_process`` is ``backend="inline"``.
    ``threads``: torch threads per worker, 1 by default (on a small or busy machine several
    threads per process are often several times slower than one). ``address``: a Ray
    cluster (``backend="ray"`` only); ``models`` may be
    :func:`assistron.experiments.ray_backend.ship`'s result with Ray. ``capture``: what each
    episode also writes (:class:`EpisodeCapture`; not on Ray). ``lockstep``: at most this many
    episodes per worker task, stepped together with batched model calls (:class:`Group`; 1:
    each alone). ``record``: a folder (in the repository) that also keeps each finished
    episode and that the sweep resumes from (:mod:`assistron.experiments.records`).
    """
    if in_process and backend not in ("local", "inline"):
        raise ConfigError(f"in_process runs episodes in this process: not with backend {backend!r}")
    executor = make_executor("inline" if in_process else backend, address=address)
    if not isinstance(models, Models) and backend != "ray":
        raise ConfigError("models shipped to Ray (ray_backend.ship) need backend='ray'")
    out_dir = Path(out_dir)
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ConfigError(
            "duplicate episode specs in the sweep (same method, user and seed): list each "
            "method, user and seed once"
        )
    if record is not None:
        _restore(record, out_dir, specs, models)
    done = {p.stem for p in (out_dir / "episodes").glob("*.json")}
    if capture is not None:
        done &= capture.written(out_dir)
    todo = sweep_groups(specs, done, lockstep)
    missing = sum(len(g.write) for g in todo)
    job = SweepJob(
        models,
        out_dir,
        max(1, min(workers, len(todo) or 1)),
        max(1, int(threads)),
        keep_chunks,
        capture,
        record=None if record is None else Path(record),
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(specs) - missing, desc="episodes", unit="ep")
    stop = watch_progress(bar, out_dir, todo) if bar else None
    try:
        executor.run(todo, job, bar)
    finally:
        if stop is not None:
            stop()
        if bar:
            bar.close()
        import shutil

        shutil.rmtree(out_dir / PROGRESS, ignore_errors=True)
        if record is not None:
            from assistron.experiments import records

            records.note_run(Path(record), "end")
    wanted = set(keys)
    return [r for r in load_results(out_dir) if r["key"] in wanted]
