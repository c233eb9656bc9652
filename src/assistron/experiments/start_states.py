"""Start states "from where people leave it": capture, a frozen data set, and a scorer.

* **capture** (:func:`run_capture_sweep`): the episodes and result files of
  :func:`assistron.experiments.harness.run_sweep`, plus the full MuJoCo state every ``every_s``
  seconds with the sub-task the user was on, its intent phase and whether the object was held;
* **freeze** a stratified sample as a data set (:func:`select`, :func:`save_dataset`; the shipped
  one is :data:`DATASET`, read with :func:`load_dataset`);
* **score** any prior alone from each state (:func:`score_prior`): the sub-task's canonical
  prompt and the gripper for ``time_s`` seconds; per sub-task reached (TCP within 3 cm of the
  object or a finger on it), succeeded (the predicate held) and the time to success.

A state is restored exactly: the scene of its seed (the default randomization), then the
integration state (``mjSTATE_INTEGRATION``). Why such states: ``docs/decisions.md``.
"""

from __future__ import annotations

import functools
import json
import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistron.errors import ConfigError, DataError, MissingFileError
from assistron.util.files import read_npz, write_npz

_log = logging.getLogger(__name__)

FORMAT = "assistron.experiments.start_states"
VERSION = 1
DATASET = Path(__file__).resolve().parent / "data" / "start_states_v1.npz"
"""The frozen data set (docs/experiments.md, "From where people leave it")."""

REACH_RADIUS_M = 0.03
"""A prior *reached* when the TCP came this close to the sub-task's reach point (or touched)."""


@dataclass(frozen=True)
class StartState:
    """One captured state. ``source``: the episode key; ``t``: seconds into the episode;
    ``into_s``: seconds since the user started ``subtask``; ``phase``: the user's intent phase
    then; ``holding``: a finger touched the sub-task's object with the gripper closed;
    ``done``: the sub-tasks already achieved; ``gripper``: the executed gripper command;
    ``state``: the MuJoCo integration state (restore with :func:`restore`)."""

    key: str
    source: str
    method: str
    user: str
    scene_seed: int
    t: float
    into_s: float
    subtask: str
    phase: str
    holding: bool
    done: tuple[str, ...]
    gripper: float
    state: np.ndarray = field(repr=False, compare=False)

    def meta(self) -> dict[str, Any]:
        """Everything but the state vector (JSON-friendly)."""
        d = asdict(self)
        d.pop("state")
        d["done"] = list(self.done)
        return d


# ----------------------------------------------------------------------------- capture
def _holding(env: Any, subtask: str, gripper_cmd: float, contacts: Sequence[str]) -> bool:
    from assistron.sim.subtasks import get_subtask

    return gripper_cmd >= 0.5 and any(get_subtask(subtask).object in c for c in contacts)


def integration_state(env: Any) -> np.ndarray:
    """The env's MuJoCo integration state (what :func:`restore` puts back)."""
    return env.snapshot().state


class _Recorder:
    """Snapshots of one episode, every ``every_s`` seconds while a sub-task is in progress (an
    episode observer, :data:`assistron.experiments.harness.Observer`)."""

    def __init__(self, spec: Any, every_s: float) -> None:
        self.spec, self.every_s, self.every = spec, every_s, 0
        self.states: list[StartState] = []
        self._tick = 0

    def __call__(self, env: Any, user: Any, loop: Any, t: float) -> None:
        from assistron.sim.subtasks import is_done

        if not self.every:
            self.every = max(1, round(self.every_s / loop.dt))
        self._tick += 1
        name = user.subtask
        if self._tick % self.every or name is None or loop.done:
            return
        if is_done(name, env.model, env.data) or getattr(user.intent, "lost", False):
            return
        start = user._task_start if user._task_start is not None else 0.0
        success = loop.info.get("success", {})
        grip = float(loop._gripper_cmd)
        key = f"{self.spec.key}__t{t:07.2f}"
        self.states.append(
            StartState(
                key,
                self.spec.key,
                self.spec.method,
                self.spec.user.name,
                int(self.spec.seed),
                round(float(t), 3),
                round(float(t - start), 3),
                name,
                str(user.phase),
                _holding(env, name, grip, loop.info.get("finger_contacts", ())),
                tuple(k for k, v in success.items() if v),
                grip,
                integration_state(env),
            )
        )

    def write(self, out_dir: Path) -> None:
        write_states(states_path(out_dir, self.spec.key), self.states)


def states_path(out_dir: str | Path, key: str) -> Path:
    """Where a capture sweep keeps the states of episode ``key``."""
    return Path(out_dir) / "states" / f"{key}.npz"


@dataclass(frozen=True)
class StateCapture:
    """The sweep's :class:`~assistron.experiments.sweep.EpisodeCapture` of start states: the
    states of every episode every ``every_s`` seconds, in ``OUT/states/KEY.npz``."""

    every_s: float = 1.0

    def start(self, spec: Any) -> _Recorder:
        return _Recorder(spec, self.every_s)

    def written(self, out_dir: Path) -> set[str]:
        return {p.name[: -len(".npz")] for p in (Path(out_dir) / "states").glob("*.npz")}


def run_episode_capturing(spec: Any, models: Any, every_s: float = 1.0):
    """:func:`assistron.experiments.harness.run_episode` (the same episode, the same result)
    and the states of the episode every ``every_s`` seconds (a list of StartState)."""
    from assistron.experiments.harness import run_episode

    recorder = StateCapture(every_s).start(spec)
    return run_episode(spec, models, observer=recorder), recorder.states


def write_states(path: Path, states: Sequence[StartState]) -> Path:
    """Write states as a plain-array ``.npz`` (no pickles), crash-safely
    (:func:`assistron.util.files.write_npz`)."""
    arrays = {
        "meta": np.array(json.dumps([s.meta() for s in states])),
        "state": np.stack([s.state for s in states]) if states else np.zeros((0, 0)),
    }
    write_npz(Path(path), FORMAT, VERSION, arrays, compressed=True)
    return Path(path)


def read_states(path: str | Path) -> list[StartState]:
    """The states of one file written by :func:`write_states`."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"no start-state file at {path}")
    data = read_npz(path, FORMAT, VERSION, "start-state")
    meta = json.loads(str(data["meta"]))
    if len(meta) != len(data["state"]) and meta:
        raise DataError(f"{path}: {len(meta)} entries but {len(data['state'])} states")
    out = []
    for m, state in zip(meta, data["state"], strict=False):
        m["done"] = tuple(m["done"])
        out.append(StartState(**m, state=np.asarray(state, np.float64)))
    return out


def run_capture_sweep(
    specs: Sequence[Any],
    models: Any,
    out: str | Path,
    workers: int = 1,
    every_s: float = 1.0,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run every spec whose result or states are not in ``out`` yet, capturing states
    (resumable): :func:`assistron.experiments.sweep.run_sweep` with a :class:`StateCapture`,
    in this process for one worker, in worker processes for more.

    ``out/episodes/KEY.json`` is what ``run_sweep`` writes (the same episodes: the same loop
    and seeds); ``out/states/KEY.npz`` holds its states.
    """
    from assistron.experiments.sweep import run_sweep

    return run_sweep(
        specs,
        models,
        Path(out),
        workers=workers,
        progress=progress,
        backend="inline" if workers <= 1 else "local",
        capture=StateCapture(every_s),
    )


def load_candidates(folders: Iterable[str | Path]) -> list[StartState]:
    """Every state captured under the sweep folders (``FOLDER/states/*.npz``)."""
    out: list[StartState] = []
    for folder in folders:
        files = sorted((Path(folder) / "states").glob("*.npz"))
        if not files:
            raise MissingFileError(f"no captured states under {folder}/states: run the capture")
        for f in files:
            out.extend(read_states(f))
    return out


# ------------------------------------------------------------------------------ freezing
def select(
    candidates: Sequence[StartState], per_cell: int = 12, seed: int = 0, min_into_s: float = 1.0
) -> list[StartState]:
    """A stratified sample: for each (source method, sub-task), ``per_cell`` states drawn
    without replacement, half of them with the object in the fingers where there are such
    states (grasps half done), each from a different episode where possible; only states at
    least ``min_into_s`` into the sub-task (after the person's first moves)."""
    rng = np.random.default_rng(seed)
    cells: dict[tuple[str, str], list[StartState]] = {}
    for s in candidates:
        if s.into_s >= min_into_s:
            cells.setdefault((s.method, s.subtask), []).append(s)
    chosen: list[StartState] = []
    for key in sorted(cells):
        pool = cells[key]
        held = [s for s in pool if s.holding]
        free = [s for s in pool if not s.holding]
        n_held = min(len(held), per_cell // 2)
        picked = _spread(held, n_held, rng) + _spread(free, per_cell - n_held, rng)
        chosen.extend(sorted(picked, key=lambda s: s.key))
    return chosen


def _spread(pool: list[StartState], n: int, rng: np.random.Generator) -> list[StartState]:
    """``n`` states of ``pool``, one episode at a time (round robin over shuffled episodes)."""
    by_ep: dict[str, list[StartState]] = {}
    for s in pool:
        by_ep.setdefault(s.source, []).append(s)
    episodes = sorted(by_ep)
    rng.shuffle(episodes)
    for e in episodes:
        rng.shuffle(by_ep[e])
    out: list[StartState] = []
    while len(out) < n and any(by_ep.values()):
        for e in episodes:
            if by_ep[e] and len(out) < n:
                out.append(by_ep[e].pop())
    return out


def save_dataset(states: Sequence[StartState], path: str | Path = DATASET) -> Path:
    """Freeze ``states`` as the data set at ``path`` (see :func:`select`)."""
    return write_states(Path(path), states)


def load_dataset(path: str | Path | None = None) -> list[StartState]:
    """The frozen start states (default: the shipped :data:`DATASET`)."""
    return read_states(DATASET if path is None else path)


@functools.cache
def _shipped() -> dict[str, StartState]:
    return {s.key: s for s in load_dataset()}


def frozen_state(key: str) -> StartState:
    """The shipped data set's state ``key``; a :class:`ConfigError` if there is none."""
    states = _shipped()
    if key not in states:
        raise ConfigError(
            f"no frozen start state {key!r} in {DATASET.name} ({len(states)} states; "
            "`benchmarks/start_state_users.py list` lists them)"
        )
    return states[key]


def start_in(loop: Any, state: StartState) -> None:
    """Begin ``loop``'s episode (after its reset on ``state``'s scene) in ``state``: its
    joints, objects and gripper command."""
    from assistron.sim.env import EnvSnapshot

    snap = EnvSnapshot(np.asarray(state.state, np.float64), 0, state.gripper >= 0.5)
    loop.start_from(loop.robot.restore(snap), state.gripper)


def start_at(loop: Any, key: str, seed: int) -> None:
    """:func:`start_in` the shipped frozen state ``key``; ``seed``, the episode's scene, must
    be the state's."""
    st = frozen_state(key)
    if int(seed) != st.scene_seed:
        raise ConfigError(f"start state {key} is on scene {st.scene_seed}; the episode's is {seed}")
    start_in(loop, st)


def user_probe_specs(
    methods: Sequence[str],
    keys: Sequence[str],
    time_limit_s: float,
    population_seed: int = 100,
    population_size: int = 17,
    **variant: Any,
) -> list[Any]:
    """The start-state probe with users: for each frozen state, each method, the state's own
    simulated person (user ``userNN`` of the population it was captured on) working on the
    state's sub-task from there for ``time_limit_s``; ``variant``: EpisodeSpec fields."""
    from assistron.experiments.harness import EpisodeSpec
    from assistron.users.profiles import population

    people = {u.name: u for u in population(population_size, seed=population_seed)}
    specs = []
    for key in keys:
        st = frozen_state(key)
        for method in methods:
            specs.append(
                EpisodeSpec(
                    method,
                    people[st.user],
                    st.scene_seed,
                    (st.subtask,),
                    time_limit_s=time_limit_s,
                    start_state=key,
                    **variant,
                )
            )
    return specs


# ------------------------------------------------------------------------------ scoring
def scoring_env(render: bool = False) -> Any:
    """The scene env the states were captured in (the experiments' default scenes)."""
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    return SceneRecoveryEnv(
        EnvConfig(render_exterior=render, render_wrist=render, max_episode_seconds=10_000.0)
    )


def restore(env: Any, state: StartState) -> dict[str, Any]:
    """Put ``env`` in ``state`` (its scene, then its integration state); the observation."""
    from assistron.sim.env import EnvSnapshot

    env.reset(seed=int(state.scene_seed))
    snap = EnvSnapshot(np.asarray(state.state, np.float64), 0, state.gripper >= 0.5)
    try:
        obs, _ = env.restore(snap)
    except ValueError as exc:
        raise DataError(f"start state {state.key}: {exc}; the scene changed: re-capture") from exc
    return obs


class PlanController:
    """A :class:`~assistron.core.interfaces.ChunkPolicy` alone: plan, execute ``replan_steps`` of
    the chunk (gripper included, as the VLA-alone baseline does), plan again. A policy that is
    not ``privileged`` sees only the cameras and the joints."""

    def __init__(self, policy: Any, replan_steps: int = 8, num_steps: int = 10, seed: int = 0):
        import torch

        self.policy, self.replan_steps, self.num_steps = policy, replan_steps, num_steps
        self.privileged = bool(getattr(policy, "privileged", False))
        self.generator = torch.Generator().manual_seed(seed)
        self.queue: list[np.ndarray] = []

    def reset(self, seed: int | None = None) -> None:
        self.queue = []
        if seed is not None:
            self.generator.manual_seed(int(seed))
        reset = getattr(self.policy, "reset", None)
        if reset is not None:
            reset()

    @property
    def needs_observation(self) -> bool:
        return not self.queue

    def act(self, obs: Any, prompt: str) -> np.ndarray:
        from assistron.core.interfaces import ChunkRequest
        from assistron.policies.training.evaluate import POLICY_OBS_KEYS

        if not self.queue:
            keys = POLICY_OBS_KEYS + (("object_poses",) if self.privileged else ())
            visible = {k: obs[k] for k in keys}
            chunk = self.policy.plan(
                ChunkRequest(visible, prompt, None, self.num_steps, generator=self.generator)
            )
            self.queue = [np.asarray(a, np.float32) for a in chunk[: self.replan_steps]]
        return self.queue.pop(0)


@dataclass
class Outcome:
    """One prior run from one start state."""

    key: str
    subtask: str
    method: str
    holding: bool
    reached: bool
    success: bool
    time_s: float | None  # seconds to success (None: not achieved)
    min_distance: float
    failure: str | None  # None, "approach", "contact", or a physics / safety reason


def score_prior(
    policy: Any,
    states: Sequence[StartState],
    time_s: float = 30.0,
    replan_steps: int = 8,
    num_steps: int = 10,
    seed: int = 0,
    progress: bool = True,
    env_factory: Callable[[], Any] | None = None,
) -> dict[str, Any]:
    """The prior alone from every state for ``time_s`` seconds (see the module docstring);
    ``{"per_subtask": ..., "per_source": ..., "outcomes": [...]}``. The noise of state ``i``
    is seeded with ``(seed, i)``."""
    from tqdm import tqdm

    from assistron.policies.training.evaluate import classify_failure, with_images
    from assistron.sim.subtasks import get_subtask

    privileged = bool(getattr(policy, "privileged", False))
    env = env_factory() if env_factory is not None else scoring_env()
    controller = PlanController(policy, replan_steps, num_steps, seed)
    max_steps = round(time_s * 15.0)
    outcomes: list[Outcome] = []
    try:
        for i, st in enumerate(tqdm(states, desc="prior from start states", disable=not progress)):
            obs = restore(env, st)
            controller.reset(seed=int(seed) * 100_003 + i)
            spec = get_subtask(st.subtask)
            site = env.model.site("tcp").id
            min_d, touched, reason, t_ok = np.inf, False, None, None
            for k in range(max_steps):
                if controller.needs_observation and not privileged:
                    obs = with_images(env, obs)
                obs, _, term, trunc, info = env.step(controller.act(obs, spec.prompt))
                tcp = env.data.site_xpos[site]
                min_d = min(
                    min_d, float(np.linalg.norm(tcp - spec.reach_point(env.model, env.data)))
                )
                touched = touched or any(spec.object in c for c in info["finger_contacts"])
                if info["success"].get(st.subtask):
                    t_ok = (k + 1) / 15.0
                    break
                if term or trunc:
                    reason = info["termination_reason"]
                    break
            ok = t_ok is not None
            failure = classify_failure(ok, min_d, REACH_RADIUS_M, touched)
            if not ok and reason not in (None, "success", "time_limit"):
                failure = reason
            outcomes.append(
                Outcome(
                    st.key,
                    st.subtask,
                    st.method,
                    st.holding,
                    bool(touched or min_d <= REACH_RADIUS_M),
                    ok,
                    t_ok,
                    float(min_d),
                    failure,
                )
            )
    finally:
        env.close()
    return {
        "protocol": {
            "time_s": time_s,
            "replan_steps": replan_steps,
            "num_steps": num_steps,
            "seed": seed,
            "reach_radius_m": REACH_RADIUS_M,
            "states": len(states),
        },
        "per_subtask": summarize(outcomes, "subtask"),
        "per_source": summarize(outcomes, "method"),
        "holding": summarize(outcomes, "holding"),
        "overall": summarize(outcomes, None)["all"],
        "outcomes": [asdict(o) for o in outcomes],
    }


def summarize(outcomes: Sequence[Outcome], by: str | None) -> dict[str, dict[str, Any]]:
    """Reached / success rates, failure counts and median time to success, per ``by`` value
    (an :class:`Outcome` field; None: all together under ``"all"``)."""
    groups: dict[str, list[Outcome]] = {}
    for o in outcomes:
        groups.setdefault("all" if by is None else str(getattr(o, by)), []).append(o)
    out = {}
    for k, rows in groups.items():
        times = [o.time_s for o in rows if o.time_s is not None]
        fails: dict[str, int] = {}
        for o in rows:
            if o.failure is not None:
                fails[o.failure] = fails.get(o.failure, 0) + 1
        out[k] = {
            "n": len(rows),
            "reached": float(np.mean([o.reached for o in rows])),
            "success": float(np.mean([o.success for o in rows])),
            "median_time_to_success_s": float(np.median(times)) if times else None,
            "failures": fails,
        }
    return out
