"""One simulated episode of a paper experiment, end to end, and resumable sweeps of them.

An :class:`EpisodeSpec` names the method (Sec. 5.1: ``direct`` joystick, ``vla`` voice only,
``assistron``; Sec. 5.2: ``assist_only`` with a blending), the simulated user and the scene
seed. :func:`run_episode` builds the system with :func:`assistron.system.build_system` (the
MuJoCo table, the IK, the policy and detector when the method needs them, the simulated user,
the loop), runs it to success or the 7-minute cut, and returns an :class:`EpisodeResult`.
:func:`run_sweep` runs many, in parallel worker processes of the standard library
(``concurrent.futures``), writing each result atomically as soon as it is done so a killed
sweep continues where it stopped.

On a cluster: ``run_sweep(..., backend="ray")`` runs one Ray task per episode
(:mod:`assistron.experiments.ray_backend`, imported only then), with the same files, resume and
failure record; each episode is a pure function of its spec and the model files.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from assistron.arbitration import ASSIST_HOLD_S, HANDOVER_COOLDOWN_S, ArbitrationConfig
from assistron.errors import ConfigError
from assistron.interfaces import Mode
from assistron.loop import LoopConfig
from assistron.methods import get_method
from assistron.system import Models, System, SystemConfig, build_system
from assistron.users.profiles import UserProfile

if TYPE_CHECKING:
    from assistron.experiments.ray_backend import ShippedModels

_log = logging.getLogger(__name__)
TIME_LIMIT_S = 420.0  # the paper's 7-minute cut


@dataclass(frozen=True)
class EpisodeSpec:
    """What to run: method, user, scene seed, sub-tasks and (for the ablation) the blending."""

    method: str
    user: UserProfile
    seed: int
    subtasks: tuple[str, ...] = ()
    blending: str = "posterior"
    time_limit_s: float = TIME_LIMIT_S
    initial_prompt: str = ""
    sigma_u_var: float | None = None  # None: LoopConfig's default Sigma_u
    assist_hold_s: float = ASSIST_HOLD_S  # arbitration timers (0 and 0: Algorithm 1 as written)
    handover_cooldown_s: float = HANDOVER_COOLDOWN_S
    assist_hold_rule: str = "timer"  # "agree": the hold also ends when the prior agrees

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", get_method(self.method).name)

    @property
    def key(self) -> str:
        """File-name key, unique within a sweep."""
        tag = (
            f"{self.method}-{self.blending}" if get_method(self.method).assist_only else self.method
        )
        return f"{tag}__{self.user.name}__seed{self.seed}"


@dataclass
class EpisodeResult:
    """Outcome of one episode (all times in seconds of simulated time)."""

    key: str
    method: str
    blending: str
    user: str
    seed: int
    subtasks: list[str]
    success: dict[str, bool]
    partial_success: float
    completed: bool
    completion_time: float
    timed_out: bool
    joystick_share: float
    voice_share: float
    mode_share: dict[str, float]
    trajectory_length: float
    termination_reason: str | None
    events: list[str] = field(default_factory=list)
    timeline: dict[str, list] = field(default_factory=dict)
    chunks: list[list[list[float]]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def system_config(spec: EpisodeSpec, models: Models, keep_chunks: bool = False) -> SystemConfig:
    """The system an episode runs: cameras only where a model needs them, the detector only
    when it can change the mode (``detector_every_step=False``)."""
    method = get_method(spec.method)
    sigma = {} if spec.sigma_u_var is None else {"sigma_u_var": float(spec.sigma_u_var)}
    hz = LoopConfig().control_hz
    arbitration = ArbitrationConfig(
        assist_hold_steps=round(spec.assist_hold_s * hz),
        handover_cooldown_steps=round(spec.handover_cooldown_s * hz),
        assist_hold_rule=spec.assist_hold_rule,  # type: ignore[arg-type]
    )
    loop = LoopConfig(
        method=method.name, blending=spec.blending, seed=spec.seed, detector_every_step=False,
        arbitration=arbitration, **sigma,
    )  # fmt: skip
    config = SystemConfig(loop=loop, models=models, time_limit_s=spec.time_limit_s,
                          prompt=spec.initial_prompt)  # fmt: skip
    if config.needs_policy and method.assist_only and not spec.initial_prompt:
        raise ConfigError("the assist-only ablation needs an initial prompt for the VLA")
    return config


def build_episode(spec: EpisodeSpec, models: Models, keep_chunks: bool = False) -> System:
    """The env, simulated user and loop for ``spec`` (see :func:`system_config`)."""
    from assistron.users.simulated import SimulatedUser

    def user(env: Any) -> SimulatedUser:
        return SimulatedUser(
            env, spec.user, method=spec.method, subtasks=spec.subtasks or None, seed=spec.seed
        )

    system = build_system(system_config(spec, models), user)
    system.loop.keep_chunks = keep_chunks
    return system


def run_episode(spec: EpisodeSpec, models: Models, keep_chunks: bool = False) -> EpisodeResult:
    """Run one episode to success, the user giving up, or the time limit.

    The env (and its offscreen GL renderers) is closed explicitly at the end.
    """
    system = build_episode(spec, models, keep_chunks)
    try:
        return _run_loop(spec, system.env, system.user, system.loop)
    finally:
        system.close()


TIMELINE_KEYS = ("t", "mode", "prompt", "p_it", "subtask", "goal_dist", "i_user", "i_ia",
                 "cos_user", "touch")  # fmt: skip
MAX_TIMELINE = 20000


class Trace:
    """Per-tick facts an episode keeps for analysis (``experiments.attribution``): the mode,
    prompt and ``p_it``; the sub-task the user works on and the hand's distance to its reach
    point; who asked for control; the cosine between the user's commanded hand velocity and
    the executed one (when the user commands); whether the fingers touch the sub-task's object.
    """

    def __init__(self, env: Any) -> None:
        from assistron.kinematics import joint_dofs
        from assistron.sim import scene as S

        self.env, self.site = env, env.model.site(S.TCP_SITE).id
        self.dofs = joint_dofs(env.model, S.ARM_JOINTS)
        self.last_tcp = env.data.site_xpos[self.site].copy()
        self.path = 0.0
        self.modes: dict[str, int] = {}
        self.joystick = self.voice = 0
        self.timeline: dict[str, list] = {k: [] for k in TIMELINE_KEYS}

    def add(self, rec: Any, subtask: str | None, info: dict[str, Any]) -> None:
        tcp = self.env.data.site_xpos[self.site]
        self.path += float(np.linalg.norm(tcp - self.last_tcp))
        self.last_tcp = tcp.copy()
        mode = rec.mode.value
        self.modes[mode] = self.modes.get(mode, 0) + 1
        if rec.mode is Mode.VOICE:
            self.voice += 1
        elif rec.i_user:
            self.joystick += 1
        if len(self.timeline["t"]) < MAX_TIMELINE:
            self._row(rec, mode, subtask, tcp, info)

    def _row(self, rec: Any, mode: str, subtask: str | None, tcp: np.ndarray, info) -> None:
        from assistron.kinematics import site_jacobian
        from assistron.sim.subtasks import get_subtask

        m, d, tl = self.env.model, self.env.data, self.timeline
        dist, touch, cos = None, False, None
        if subtask is not None:
            spec = get_subtask(subtask)
            dist = round(float(np.linalg.norm(tcp - spec.reach_point(m, d))), 4)
            touch = any(spec.object in c for c in info.get("finger_contacts", ()))
        if rec.user_qd is not None:
            jac = site_jacobian(m, d, self.site, self.dofs)[:3]
            want, got = jac @ np.asarray(rec.user_qd), jac @ np.asarray(rec.executed[:7])
            norm = float(np.linalg.norm(want) * np.linalg.norm(got))
            cos = round(float(want @ got) / norm, 3) if norm > 1e-12 else 0.0
        for key, value in (("t", round(rec.t, 3)), ("mode", mode), ("prompt", rec.prompt),
                           ("p_it", None if rec.p_it is None else round(rec.p_it, 3)),
                           ("subtask", subtask), ("goal_dist", dist), ("i_user", rec.i_user),
                           ("i_ia", rec.i_ia), ("cos_user", cos), ("touch", touch)):  # fmt: skip
            tl[key].append(value)


def _run_loop(spec: EpisodeSpec, env: Any, user: Any, loop: Any) -> EpisodeResult:
    loop.reset(seed=spec.seed)
    trace = Trace(env)
    max_steps = round(spec.time_limit_s * loop.config.control_hz)
    targets = spec.subtasks or tuple(loop.info.get("success", {}).keys())
    completion = None
    for _ in range(max_steps):
        working_on = user.subtask
        rec = loop.step()
        trace.add(rec, working_on, loop.info)
        success = loop.info.get("success", {})
        if targets and all(success.get(k, False) for k in targets):
            completion = rec.t + loop.dt
            break
        if loop.done or user.subtask is None:
            break
    return _result(spec, loop, trace, targets, completion, max_steps)


def _result(spec, loop, trace: Trace, targets, completion, max_steps) -> EpisodeResult:
    steps = max(1, len(loop.records))
    success = {k: bool(v) for k, v in loop.info.get("success", {}).items()}
    scored = {k: success.get(k, False) for k in targets} if targets else success
    completed = completion is not None
    return EpisodeResult(
        key=spec.key,
        method=spec.method,
        blending=spec.blending,
        user=spec.user.name,
        seed=spec.seed,
        subtasks=list(targets),
        success=scored,
        partial_success=sum(scored.values()) / max(1, len(scored)),
        completed=completed,
        completion_time=float(completion) if completed else float(spec.time_limit_s),
        timed_out=not completed and steps >= max_steps,
        joystick_share=trace.joystick / steps,
        voice_share=trace.voice / steps,
        mode_share={k: v / steps for k, v in sorted(trace.modes.items())},
        trajectory_length=trace.path,
        termination_reason=loop.info.get("termination_reason"),
        events=list(loop.events[:50]),
        timeline=trace.timeline,
        chunks=[c.tolist() for c in loop.chunks] if loop.keep_chunks else [],
    )


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """Write JSON to ``path`` through a temporary file and ``os.replace`` (crash-safe)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_results(out_dir: Path) -> list[dict[str, Any]]:
    """Every finished episode result under ``out_dir/episodes``."""
    folder = Path(out_dir) / "episodes"
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]


def common_users(results: Sequence[dict[str, Any]], group: str) -> list[dict[str, Any]]:
    """Only the (user, seed) pairs that ran under every ``group`` value (method / blending).

    A sweep grown with ``--run-users`` may hold more users for a cheap method (Direct) than for
    the others; comparing means over different users would confound method and user skill.
    """
    groups: dict[str, set[tuple[str, int]]] = {}
    for r in results:
        groups.setdefault(r[group], set()).add((r["user"], r["seed"]))
    if not groups:
        return []
    both = set.intersection(*groups.values())
    return [r for r in results if (r["user"], r["seed"]) in both]


def _worker(spec: EpisodeSpec, models: Models, keep_chunks: bool, threads: int, out: str):
    import torch

    torch.set_num_threads(threads)
    result = run_episode(spec, models, keep_chunks)
    write_json_atomic(Path(out) / "episodes" / f"{spec.key}.json", result.to_dict())
    return spec.key


BACKENDS = ("local", "ray")
"""Executors of :func:`run_sweep`: the standard-library process pool, or Ray tasks."""


def run_sweep(
    specs: Sequence[EpisodeSpec],
    models: Models | ShippedModels,
    out_dir: Path,
    workers: int = 1,
    keep_chunks: bool = False,
    progress: bool = True,
    in_process: bool = False,
    threads: int = 1,
    backend: str = "local",
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Run every spec whose result is not on disk yet; return all results of ``out_dir``.

    Episodes run in worker processes, so one that crashes (we have seen a segfault inside a
    native library) is recorded in ``failures.json`` and the sweep goes on; ``in_process``
    runs them in this process instead (faster start-up, for tests and debugging).
    ``threads``: torch threads per worker. 1 by default: on a small or busy machine several
    threads per process are often several times slower than one (measured on 2 cores: a
    2-thread worker beside one other process ran about 10x slower than expected).
    ``backend``: ``"local"`` (the process pool above) or ``"ray"`` (one Ray task per episode
    on the cluster at ``address``, or on a local Ray with ``workers`` CPUs; an episode that
    raises is recorded in ``failures.json`` too; ``models`` may then be
    :func:`assistron.experiments.ray_backend.ship`'s result; see that module).
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if backend != "ray" and address is not None:
        raise ConfigError("--address names a Ray cluster: use it with --backend ray")
    if backend == "ray" and in_process:
        raise ConfigError("in_process runs episodes in this process: use backend='local'")
    if backend != "ray" and not isinstance(models, Models):
        raise ConfigError("models shipped to Ray (ray_backend.ship) need backend='ray'")
    out_dir = Path(out_dir)
    done = {p.stem for p in (out_dir / "episodes").glob("*.json")}
    todo = [s for s in specs if s.key not in done]
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("duplicate episode specs in the sweep (same method, user and seed)")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(specs) - len(todo), desc="episodes", unit="ep")
    workers = max(1, min(workers, len(todo) or 1))
    threads = max(1, int(threads))
    try:
        if in_process:
            for spec in todo:
                _worker(spec, models, keep_chunks, threads, str(out_dir))
                if bar:
                    bar.update(1)
        elif backend == "ray":
            from assistron.experiments import ray_backend

            ray_backend.run(todo, models, out_dir, workers, keep_chunks, threads, bar, address)
        else:
            _parallel(todo, models, keep_chunks, threads, out_dir, workers, bar)
    finally:
        if bar:
            bar.close()
    wanted = set(keys)
    return [r for r in load_results(out_dir) if r["key"] in wanted]


def _parallel(todo, models, keep_chunks, threads, out_dir: Path, workers: int, bar) -> None:
    """Run specs in worker processes; survive a worker that dies (segfault, OOM kill).

    A crashed worker breaks the whole pool, and the pool cannot say which episode killed it.
    The specs not finished yet then run one per fresh single-worker pool, so a crash is
    attributed exactly: that episode is recorded in ``failures.json`` (and missing from the
    results) instead of stopping the sweep.
    """
    import multiprocessing as mp
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")

    def run(batch: list[EpisodeSpec], n: int) -> set[str]:
        done: set[str] = set()
        with ProcessPoolExecutor(n, mp_context=ctx, initializer=_exit_with_parent,
                                 initargs=(os.getpid(),)) as pool:  # fmt: skip
            futures = {
                pool.submit(_worker, s, models, keep_chunks, threads, str(out_dir)): s
                for s in batch
            }
            for fut in as_completed(futures):
                try:
                    fut.result()
                except BrokenProcessPool:
                    continue
                done.add(futures[fut].key)
                if bar:
                    bar.update(1)
        return done

    finished = run(list(todo), workers)
    failures = {}
    for spec in [s for s in todo if s.key not in finished]:
        if not run([spec], 1):
            failures[spec.key] = "the worker process died while running this episode"
    if failures:
        write_json_atomic(out_dir / "failures.json", failures)
        _log.warning("%d episode(s) crashed their worker; see %s", len(failures),
                     out_dir / "failures.json")  # fmt: skip


def _exit_with_parent(parent: int, period_s: float = 2.0) -> None:
    """Worker initializer: end this worker when the sweep that started it is gone.

    A worker of a sweep killed with SIGKILL kept running (we found two still busy 2 h later,
    blocked on a result pipe nobody read), taking CPU from the next measurement.
    """
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def specs_for(
    methods: Iterable[str],
    users: Sequence[UserProfile],
    seed: int = 0,
    subtasks: tuple[str, ...] = (),
    blendings: Iterable[str] = ("posterior",),
    repeats: int = 1,
    time_limit_s: float = TIME_LIMIT_S,
    initial_prompt: str = "",
    sigma_u_var: float | None = None,
    assist_hold_s: float = ASSIST_HOLD_S,
    handover_cooldown_s: float = HANDOVER_COOLDOWN_S,
    assist_hold_rule: str = "timer",
) -> list[EpisodeSpec]:
    """The cross product methods x users (x blendings for assist-only methods) x repeats.

    User ``i`` sees scene seed ``seed + i`` (its repeats ``seed + i + 1000 r``), the same
    scene under every method, as the paper's participants saw the same table.
    """
    out = []
    for r in range(repeats):
        for i, user in enumerate(users):
            s = seed + i + 1000 * r
            for method in methods:
                for b in blendings if get_method(method).assist_only else ("posterior",):
                    spec = EpisodeSpec(
                        method, user, s, subtasks, b, time_limit_s, initial_prompt, sigma_u_var,
                        assist_hold_s, handover_cooldown_s, assist_hold_rule=assist_hold_rule,
                    )  # fmt: skip
                    out.append(spec)
    return out
