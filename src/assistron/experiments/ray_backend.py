"""The Ray executor of :func:`~assistron.experiments.sweep.run_sweep`: one Ray task per group.

A task runs one :class:`~assistron.experiments.sweep.Group` of episodes in lockstep with the local
pool's worker (:func:`~assistron.experiments.sweep.run_group`), and ``run_sweep(...,
backend="ray", address=None)`` keeps the local pool's contract (only missing episodes run, each
result written atomically when its task finishes, failures in ``OUT/failures.json``). No shared
file system: local model files are shipped through the object store (:func:`ship`) and cached by
sha256 on the worker (:func:`materialize`); hub ids and ``ws://`` specs pass through. Each task
asks for ``num_cpus=threads`` (1 by default) and runs torch with that many threads. ``address``:
an existing cluster (``"auto"`` or ``HOST:6379``); without it a local Ray with
``num_cpus=workers`` is started and shut down; an existing ``ray.init`` session is used as it is.
This module imports ray; :mod:`assistron.experiments.sweep` imports it only for ``backend="ray"``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import socket
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistron.assembly.system import DEFAULT_DETECTOR, DEFAULT_POLICY, Models
from assistron.errors import ConfigError, MissingFileError
from assistron.experiments.harness import EpisodeSpec, model_names, write_json_atomic
from assistron.experiments.sweep import (
    Group,
    SweepJob,
    register_executor,
    run_group,
    store_result,
)
from assistron.util.files import atomic_write_bytes

try:
    import ray
    import ray.exceptions
except ImportError as exc:  # pragma: no cover - ray is a dependency of assistron
    raise ConfigError(
        "the Ray backend needs ray: `pip install 'ray>=2.40'` (or use --backend local)"
    ) from exc

_log = logging.getLogger(__name__)

CACHE_ENV = "ASSISTRON_RAY_CACHE"
"""Environment variable (on the workers) of the model cache folder; default
``$TMPDIR/assistron-models``. Files live at ``CACHE/<sha256>/<name>``."""

CONNECT_TIMEOUT_S = 5.0
_FIX_ADDRESS = (
    "start the head with `ray start --head` (port 6379) and pass --address HOST:6379, or "
    "--address auto on a machine of the cluster; leave --address out for a local Ray"
)


@dataclass(frozen=True)
class Blob:
    """A model file or folder in the object store.

    ``ref``: an ``ObjectRef`` to the file's bytes, or (``folder``) to ``{relative path: bytes}``.
    ``sha256``: of the file's bytes; of a folder, of its manifest (:func:`_folder_digest`).
    """

    name: str
    sha256: str
    size: int
    ref: Any
    folder: bool = False


@dataclass(frozen=True)
class ShippedModels:
    """:class:`~assistron.assembly.system.Models` whose local files are in the object store.

    ``policy`` / ``detector``: the shipped file (None: the spec passes through unchanged, or
    the sweep does not need that model). ``policy_backend``: the policy spec's backend, so the
    worker's spec is ``<backend>:<materialized path>``.
    """

    models: Models
    policy: Blob | None = None
    policy_backend: str = "embedded"
    detector: Blob | None = None

    def materialize(self, cache: str | Path | None = None) -> Models:
        """The worker's :class:`Models`: shipped files replaced by their local cache paths."""
        policy, detector = self.models.policy, self.models.detector
        if self.policy is not None:
            policy = f"{self.policy_backend}:{materialize(self.policy, cache)}"
        if self.detector is not None:
            detector = str(materialize(self.detector, cache))
        return Models(policy, detector)


def ship(models: Models, specs: Sequence[EpisodeSpec] | None = None) -> ShippedModels:
    """Put the local model files ``specs`` need (all of them when None) into the object store.

    Needs an initialized Ray (``ray.init``). The default checkpoint / weights are shipped too,
    so every worker runs the driver's models. Raises :class:`MissingFileError` (naming the
    fix) when a local model file is missing.
    """
    from assistron.policies.registry import parse_policy

    need_policy = need_detector = True
    if specs is not None:
        configs = [s.system_config(models) for s in specs]
        need_policy = any(c.needs_policy for c in configs)
        need_detector = any(c.needs_detector for c in configs)
    policy, backend = None, "embedded"
    if need_policy:
        spec = parse_policy(models.policy)
        backend = spec.backend
        path = _policy_source(spec.backend, spec.target)
        policy = None if path is None else _put(path)
    detector = None
    if need_detector:
        path = Path(models.detector) if models.detector is not None else DEFAULT_DETECTOR
        if not path.is_file():
            raise MissingFileError(
                f"detector weights {path} not found; train them with `assistron detector train` "
                "or pass --detector PATH"
            )
        detector = _put(path)
    return ShippedModels(models, policy, backend, detector)


def _policy_source(backend: str, target: str | None) -> Path | None:
    """The local file or folder a policy spec loads (None: a hub id or a server URL)."""
    if backend == "remote":
        return None
    if backend == "embedded":
        path = Path(target) if target is not None else DEFAULT_POLICY
        if path.is_dir():
            path = path / "last.pt"  # what load_checkpoint reads of a training folder
        if not path.is_file():
            raise MissingFileError(
                f"policy checkpoint {path} not found; train one with `assistron policy train` "
                "or pass --policy embedded (the shipped one)"
            )
        return path
    if target is not None and Path(target).expanduser().exists():
        return Path(target).expanduser()
    return None  # e.g. lerobot:HUB_ID: each worker resolves it itself


def _put(path: Path) -> Blob:
    if path.is_dir():
        entries = {
            p.relative_to(path).as_posix(): p.read_bytes()
            for p in sorted(path.rglob("*"))
            if p.is_file()
        }
        blob = Blob(
            path.name,
            _folder_digest(entries),
            sum(map(len, entries.values())),
            ray.put(entries),
            folder=True,
        )
    else:
        data = path.read_bytes()
        blob = Blob(path.name, hashlib.sha256(data).hexdigest(), len(data), ray.put(data))
    _log.info(
        "shipping %s to the workers (%.1f MB, sha256 %s)", path, blob.size / 1e6, blob.sha256[:12]
    )
    return blob


def _folder_digest(entries: Mapping[str, bytes]) -> str:
    """sha256 of a folder: of the lines ``<relative path>\\0<sha256 of the file>``, sorted."""
    h = hashlib.sha256()
    for rel in sorted(entries):
        h.update(f"{rel}\0{hashlib.sha256(entries[rel]).hexdigest()}\n".encode())
    return h.hexdigest()


def _digest_on_disk(path: Path, folder: bool) -> str | None:
    try:
        if folder:
            files = sorted(p for p in path.rglob("*") if p.is_file())
            return _folder_digest({p.relative_to(path).as_posix(): p.read_bytes() for p in files})
        h = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    except OSError:
        return None


_MATERIALIZED: set[Path] = set()  # cache paths this process checked (once per process)


def cache_root(cache: str | Path | None = None) -> Path:
    """The model cache folder: ``cache``, else ``$ASSISTRON_RAY_CACHE``, else
    ``$TMPDIR/assistron-models``."""
    if cache is not None:
        return Path(cache)
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path(tempfile.gettempdir()) / "assistron-models"


def materialize(blob: Blob, cache: str | Path | None = None) -> Path:
    """The local path of a shipped model: ``CACHE/<sha256>/<name>``, fetched from the object
    store unless a file with that checksum is already there."""
    final = cache_root(cache) / blob.sha256 / blob.name
    if final in _MATERIALIZED and final.exists():
        return final
    if _digest_on_disk(final, blob.folder) != blob.sha256:
        data = ray.get(blob.ref)
        got = _folder_digest(data) if blob.folder else hashlib.sha256(data).hexdigest()
        if got != blob.sha256:
            raise ConfigError(
                f"model {blob.name} arrived with sha256 {got}, expected {blob.sha256}: the "
                "object store returned other bytes; rerun the sweep (the episode is retried)"
            )
        final.parent.mkdir(parents=True, exist_ok=True)
        (_write_folder if blob.folder else _write_file)(final, data)
        _log.debug("materialized %s at %s", blob.name, final)
    _MATERIALIZED.add(final)
    return final


def _write_file(final: Path, data: bytes) -> None:
    atomic_write_bytes(final, data)  # a worker beside this one sees the whole file or none


def _write_folder(final: Path, entries: Mapping[str, bytes]) -> None:
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}."))
    try:
        for rel, data in entries.items():
            target = tmp / rel
            if Path(rel).is_absolute() or ".." in Path(rel).parts:
                raise ConfigError(f"refusing a shipped file outside its folder: {rel!r}")
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        shutil.rmtree(final, ignore_errors=True)  # a stale or damaged copy
        try:
            tmp.rename(final)
        except OSError:  # a worker beside this one renamed its copy first
            if _digest_on_disk(final, True) != _folder_digest(entries):
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _group(group: Group, shipped: ShippedModels, keep_chunks: bool, threads: int):
    """One Ray task: materialize the models, run the group, return ``{key: result dict}`` of
    its episodes to write (an episode that raised: ``{key: "the episode raised ..."}``)."""
    job = SweepJob(None, Path("."), threads=threads, keep_chunks=keep_chunks, progress=False)
    answers = run_group(group, job, shipped.materialize())
    for answer in answers.values():  # the driver's model names, not the worker's cache paths
        if isinstance(answer, dict):
            answer["protocol"] |= model_names(shipped.models)
    return {key: _raised(a) if isinstance(a, Exception) else a for key, a in answers.items()}


def _raised(exc: Exception) -> str:
    return f"the episode raised {type(exc).__name__}: {str(exc).strip()[:500]}"


def check_address(address: str) -> None:
    """Fail fast, naming the fix, when ``HOST:PORT`` does not accept connections (``ray.init``
    itself retries for minutes). ``auto`` / ``local`` are left to Ray."""
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        if text not in ("auto", "local"):
            raise ConfigError(f"--address {address!r} is not HOST:PORT or auto; {_FIX_ADDRESS}")
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise ConfigError(
            f"no Ray cluster answers at {address} ({exc.strerror or exc}); {_FIX_ADDRESS}"
        ) from exc


def connect(address: str | None, workers: int) -> bool:
    """Join ``address`` or start a local Ray with ``workers`` CPUs; False when the caller's
    Ray session is used as it is (then it is left running)."""
    if address is not None:
        check_address(address)
    if ray.is_initialized():
        return False
    quiet = {"include_dashboard": False, "logging_level": logging.WARNING}
    if address is None:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reports home from a local Ray
        ray.init(address="local", num_cpus=workers, **quiet)
        return True
    try:
        ray.init(address=address, **quiet)
    except ConnectionError as exc:
        raise ConfigError(
            f"could not join the Ray cluster at {address}: {exc}; {_FIX_ADDRESS}"
        ) from exc
    return True


def run(
    todo: Sequence[Group],
    models: Models | ShippedModels,
    out_dir: Path,
    workers: int = 1,
    keep_chunks: bool = False,
    threads: int = 1,
    bar: Any = None,
    address: str | None = None,
    record: Path | None = None,
) -> dict[str, str]:
    """Run ``todo`` as Ray tasks (one per group); write each result as its group finishes
    (into ``record`` too, if given: :mod:`assistron.experiments.records`); return the
    failures (``{key: reason}``, also written to ``out_dir/failures.json``)."""
    out_dir = Path(out_dir)
    if not todo:
        _record_failures(out_dir, {})
        return {}
    started = connect(address, workers)
    failures: dict[str, str] = {}
    try:
        specs = [s for g in todo for s in g.specs]
        shipped = models if isinstance(models, ShippedModels) else ship(models, specs)
        # max_retries: a dead worker is retried once, like the local pool's fresh process; an
        # exception is deterministic (same spec, same models) and is not retried.
        task = ray.remote(num_cpus=threads, max_retries=1)(_group)
        pending = {task.remote(g, shipped, keep_chunks, threads): g for g in todo}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    _finish(pending.pop(ref), ref, out_dir, failures, bar, record)
        except BaseException:  # interrupted: stop the tasks not finished yet
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
    _record_failures(out_dir, failures)
    return failures


def _finish(
    group: Group,
    ref: Any,
    out_dir: Path,
    failures: dict[str, str],
    bar: Any,
    record: Path | None = None,
) -> None:
    """Write a finished group's results; its failures (a raise, a dead worker) into
    ``failures``."""
    try:
        answers = ray.get(ref)
    except ray.exceptions.RayError as exc:
        for key in sorted(group.write):
            failures[key] = _reason(exc)
            _log.warning("episode %s failed: %s", key, failures[key])
        return
    for key, answer in answers.items():
        if isinstance(answer, str):
            failures[key] = answer
            _log.warning("episode %s failed: %s", key, answer)
            continue
        store_result(out_dir, record, key, answer)
        if bar:
            bar.update(1)


@register_executor("ray")
class RayExecutor:
    """:func:`run` behind the sweep's executor interface (``address``: a cluster, or None for a
    local Ray with ``workers`` CPUs)."""

    def __init__(self, address: str | None = None) -> None:
        self.address = address

    def run(self, todo: Sequence[Group], job: SweepJob, bar: Any) -> dict[str, str]:
        if job.capture is not None:  # its files would be written on the cluster's workers
            raise ConfigError("a sweep that captures per-episode files runs locally, not on Ray")
        return run(
            todo,
            job.models,
            job.out_dir,
            job.workers,
            job.keep_chunks,
            job.threads,
            bar,
            self.address,
            job.record,
        )


def _record_failures(out_dir: Path, failures: dict[str, str]) -> None:
    """``failures.json``: this run's failures, plus earlier ones still missing from
    ``episodes/``; removed when nothing is left (a rerun that finished them)."""
    path = out_dir / "failures.json"
    try:
        earlier = json.loads(path.read_text())
    except (OSError, ValueError):
        earlier = {}
    earlier = earlier if isinstance(earlier, dict) else {}
    done = {p.stem for p in (out_dir / "episodes").glob("*.json")}
    merged = {k: v for k, v in earlier.items() if k not in done} | failures
    if merged:
        write_json_atomic(path, merged)
    elif path.exists():
        path.unlink()
    if failures:
        _log.warning("%d episode(s) failed; see %s", len(failures), path)


def _reason(exc: Exception) -> str:
    """What failures.json says about a failed task."""
    if isinstance(exc, ray.exceptions.RayTaskError):
        cause = exc.cause if exc.cause is not None else exc
        return f"the episode raised {type(cause).__name__}: {str(cause).strip()[:500]}"
    return f"the worker process died while running this episode ({type(exc).__name__})"
