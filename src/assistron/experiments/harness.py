"""One simulated episode of a paper experiment, end to end.

An :class:`EpisodeSpec` names the method (Sec. 5.1: ``direct`` joystick, ``vla`` voice only,
``assistron``; Sec. 5.2: ``assist_only`` with a blending), the simulated user and the scene
seed. :func:`run_episode` builds the system with :func:`assistron.assembly.system.build_system` (the
MuJoCo table, the IK, the policy and detector when the method needs them, the simulated user,
the loop), runs it to success or the 7-minute cut, and returns an :class:`EpisodeResult`.
:mod:`assistron.experiments.sweep` runs many (resumable; in this process, worker processes or
Ray tasks); each episode is a pure function of its spec and the model files.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from assistron.assembly.system import Models, System, SystemConfig, build_system
from assistron.control.arbitration import ASSIST_HOLD_S, HANDOVER_COOLDOWN_S, ArbitrationConfig
from assistron.control.loop import LoopConfig
from assistron.control.methods import get_method
from assistron.core.interfaces import Mode
from assistron.errors import ConfigError
from assistron.users.profiles import UserProfile
from assistron.util.files import atomic_write_bytes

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
    # the inference delay, simulated in simulated time (a DelayModel spec, seeded by the scene:
    # results do not depend on the machine's load), with synchronous execution (a planning tick
    # stalls the loop: the robot side coasts) or asynchronous (real-time chunking); None and
    # "sync": Algorithm 1 step by step, planning instantaneous
    simulated_delay: str | None = None
    execution: Literal["sync", "async"] = "sync"
    assist_hold_rule: str = "timer"  # arbitration.HOLD_RULES
    # the arm's start joints moved by this much (rad, a seeded sign per joint): 1e-9 measures
    # how much an episode's outcome depends on last-bit differences (docs/experiments.md)
    perturb_rad: float = 0.0
    # the fusion's own parameters (``blenders``: posterior's jacobian, prior_std, max_weight)
    blend_params: Mapping[str, Any] = field(default_factory=dict)
    assist_hold_max_s: float = 10.0  # the longest the until_agree / contact holds last
    tau_it_release: float | None = None  # hysteresis of the detector's interaction in ASSIST
    intent_handover_s: float | None = None  # ArbitrationConfig.intent_handover_steps, in s
    # the cameras' size: "consumer" (each at what its models read, SystemConfig.render_at) or
    # "full" (224 pixels, every consumer resizing: the path before lockstep, for comparisons)
    render_at: Literal["consumer", "full"] = "consumer"
    render_scale: float = 2.0  # "consumer": times the largest size a model reads (1: exactly)
    # begin from a frozen start state (its key in experiments.start_states' shipped data set;
    # seed and subtasks must be that state's): the start-state probe with users
    start_state: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", get_method(self.method).name)
        if self.execution not in ("sync", "async"):
            raise ConfigError(f"execution must be sync or async; got {self.execution!r}")
        if self.render_at not in ("consumer", "full"):
            raise ConfigError(f"render_at must be consumer or full; got {self.render_at!r}")

    def protocol(self, loop: LoopConfig) -> dict[str, Any]:
        """What this episode ran, for its result file: the method and fusion with every
        parameter as ``loop`` has it, the arbitration timers, the execution, the cut."""
        arb = loop.arbitration
        return {
            "method": self.method,
            "blending": loop.blending,
            "blend_params": dict(loop.blend_params),
            "sigma_u_var": loop.sigma_u_var,
            "assist_hold_steps": arb.assist_hold_steps,
            "handover_cooldown_steps": arb.handover_cooldown_steps,
            "assist_hold_rule": arb.assist_hold_rule,
            "assist_hold_max_steps": arb.assist_hold_max_steps,
            "tau_it": arb.tau_it,
            "tau_it_release": arb.tau_it_release,
            "intent_handover_steps": arb.intent_handover_steps,
            "execution": loop.execution,
            "simulated_delay": loop.simulated_delay,
            "time_limit_s": self.time_limit_s,
            "subtasks": list(self.subtasks),
            "initial_prompt": self.initial_prompt,
            "perturb_rad": self.perturb_rad,
            "render_at": self.render_at,
            "render_scale": self.render_scale,
            "user": self.user.name,
            **({"start_state": self.start_state} if self.start_state else {}),
        }

    @property
    def key(self) -> str:
        """File-name key, unique within a sweep."""
        tag = (
            f"{self.method}-{self.blending}" if get_method(self.method).assist_only else self.method
        )
        nudge = f"__perturb{self.perturb_rad:g}" if self.perturb_rad else ""
        start = f"__from-{self.start_state}" if self.start_state else ""
        return f"{tag}__{self.user.name}__seed{self.seed}{nudge}{start}"

    def system_config(self, models: Models) -> SystemConfig:
        """The system this episode runs: cameras only where a model needs them, the detector
        only when it can change the mode (``detector_every_step=False``), a simulated delay
        (never wall time) when asynchronous."""
        method = get_method(self.method)
        sigma = {} if self.sigma_u_var is None else {"sigma_u_var": float(self.sigma_u_var)}
        hz = LoopConfig().control_hz
        arbitration = ArbitrationConfig(
            assist_hold_steps=round(self.assist_hold_s * hz),
            handover_cooldown_steps=round(self.handover_cooldown_s * hz),
            assist_hold_rule=self.assist_hold_rule,  # type: ignore[arg-type]
            assist_hold_max_steps=round(self.assist_hold_max_s * hz),
            tau_it_release=self.tau_it_release,
            intent_handover_steps=None
            if self.intent_handover_s is None
            else max(1, round(self.intent_handover_s * hz)),
        )
        delay = "0" if self.execution == "async" and self.simulated_delay is None else None
        loop = LoopConfig(
            method=method.name,
            blending=self.blending,
            seed=self.seed,
            detector_every_step=False,
            arbitration=arbitration,
            execution=self.execution,
            simulated_delay=self.simulated_delay or delay,
            blend_params=dict(self.blend_params),
            **sigma,
        )
        config = SystemConfig(
            loop=loop,
            models=models,
            time_limit_s=self.time_limit_s,
            prompt=self.initial_prompt,
            render_at=self.render_at,  # type: ignore[arg-type]
            render_scale=self.render_scale,
        )
        if config.needs_policy and method.assist_only and not self.initial_prompt:
            raise ConfigError("the assist-only ablation needs an initial prompt for the VLA")
        return config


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
    # how the chunks were executed: sync/async, the simulated delay, chunks started, periods
    # the robot side coasted while a synchronous tick planned, ticks an async loop held for
    # want of a chunk, and the inter-chunk jumps (smoothness.boundary_jumps)
    execution: dict[str, Any] = field(default_factory=dict)
    # what ran: the episode's variant as the loop got it (EpisodeSpec.protocol)
    protocol: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def build_episode(spec: EpisodeSpec, models: Models, keep_chunks: bool = False) -> System:
    """The env, simulated user and loop for ``spec`` (see :meth:`EpisodeSpec.system_config`)."""
    from assistron.users.simulated import SimulatedUser

    def user(robot: Any) -> SimulatedUser:  # the simulated table's robot: its env
        return SimulatedUser(
            robot.env,
            spec.user,
            method=spec.method,
            subtasks=spec.subtasks or None,
            seed=spec.seed,
        )

    system = build_system(spec.system_config(models), user)
    system.loop.keep_chunks = keep_chunks
    return system


Observer = Callable[[Any, Any, Any, float], None]
"""``observer(env, user, loop, t)``: called after every tick that does not end the episode,
``t`` the simulated time after the tick (e.g. ``start_states``' capture of MuJoCo states)."""


def run_episode(
    spec: EpisodeSpec,
    models: Models,
    keep_chunks: bool = False,
    observer: Observer | None = None,
    attach: Callable[[System], None] | None = None,
) -> EpisodeResult:
    """Run one episode to success, the user giving up, or the time limit.

    ``observer`` (optional) sees the env, user and loop after each tick that does not end the
    episode; it does not change the episode. ``attach`` (optional) gets the built system
    before the first tick (the lockstep worker puts its batching stand-ins for the policy and
    the detector into the loop there). The env (and its offscreen GL renderers) is closed
    explicitly at the end.
    """
    system = build_episode(spec, models, keep_chunks)
    try:
        if attach is not None:
            attach(system)
        result = _run_loop(spec, system.env, system.user, system.loop, observer)
    finally:
        system.close()
    result.protocol |= model_names(models)
    return result


def model_names(models: Models) -> dict[str, str]:
    """The protocol's names for the models: what the sweep was given (a worker that runs a
    shipped copy names the driver's path, so results do not depend on where a worker ran)."""
    shipped = "the shipped default"
    return {"policy": models.policy or shipped, "detector": models.detector or shipped}


TIMELINE_KEYS = (
    "t",
    "mode",
    "prompt",
    "p_it",
    "subtask",
    "goal_dist",
    "aim",
    "i_user",
    "i_ia",
    "cos_user",
    "touch",
)
MAX_TIMELINE = 20000


class Trace:
    """Per-tick facts an episode keeps for analysis (``experiments.attribution``): the mode,
    prompt and ``p_it``; the sub-task the user works on and the hand's distance to what the
    user aims at (``aim``: the user's body in work, e.g. the drawer while the grape's plan opens
    it; None: the sub-task's reach point); who asked for control; the cosine between the
    user's commanded hand velocity and the executed one (when the user commands at least
    ``attribution.MIN_COMMAND_MPS``); whether the fingers touch the sub-task's object.
    """

    def __init__(self, env: Any) -> None:
        from assistron.core.kinematics import joint_dofs
        from assistron.sim.scene import ARM_JOINTS, TCP_SITE

        self.env, self.site = env, env.model.site(TCP_SITE).id
        self.dofs = joint_dofs(env.model, ARM_JOINTS)
        self.last_tcp = env.data.site_xpos[self.site].copy()
        self.path = 0.0
        self.modes: dict[str, int] = {}
        self.joystick = self.voice = 0
        self.timeline: dict[str, list] = {k: [] for k in TIMELINE_KEYS}

    def add(
        self, rec: Any, subtask: str | None, info: dict[str, Any], aim: str | None = None
    ) -> None:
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
            self._row(rec, mode, subtask, tcp, info, aim)

    def _row(self, rec: Any, mode: str, subtask: str | None, tcp: np.ndarray, info, aim) -> None:
        from assistron.core.kinematics import site_jacobian
        from assistron.experiments.attribution import command_cosine
        from assistron.sim.subtasks import aim_point, get_subtask

        m, d, tl = self.env.model, self.env.data, self.timeline
        dist, touch, cos = None, False, None
        if subtask is not None:
            spec = get_subtask(subtask)
            dist = round(float(np.linalg.norm(tcp - aim_point(subtask, aim, m, d))), 4)
            touch = any(spec.object in c for c in info.get("finger_contacts", ()))
        if rec.user_qd is not None:
            jac = site_jacobian(m, d, self.site, self.dofs)[:3]
            want, got = jac @ np.asarray(rec.user_qd), jac @ np.asarray(rec.executed[:7])
            cos = command_cosine(want, got)
        for key, value in (
            ("t", round(rec.t, 3)),
            ("mode", mode),
            ("prompt", rec.prompt),
            ("p_it", None if rec.p_it is None else round(rec.p_it, 3)),
            ("subtask", subtask),
            ("goal_dist", dist),
            ("aim", aim),
            ("i_user", rec.i_user),
            ("i_ia", rec.i_ia),
            ("cos_user", cos),
            ("touch", touch),
        ):
            tl[key].append(value)


def _run_loop(
    spec: EpisodeSpec, env: Any, user: Any, loop: Any, observer: Observer | None = None
) -> EpisodeResult:
    loop.reset(seed=spec.seed)
    if spec.perturb_rad:
        perturb_start(loop, env, spec.perturb_rad, spec.seed)
    if spec.start_state:
        from assistron.experiments.start_states import start_at

        start_at(loop, spec.start_state, spec.seed)
    trace = Trace(env)
    max_steps = round(spec.time_limit_s * loop.config.control_hz)
    targets = spec.subtasks or tuple(loop.info.get("success", {}).keys())
    completion = None
    while len(loop.records) < max_steps:
        working_on, aim, seen = user.subtask, getattr(user, "aim", None), len(loop.records)
        loop.step()
        for rec in loop.records[seen:]:  # with a sync stall: the coasted periods, then the tick
            trace.add(rec, working_on, loop.info, aim)
        success = loop.info.get("success", {})
        if targets and all(success.get(k, False) for k in targets):
            completion = rec.t + loop.dt
            break
        if loop.done or user.subtask is None:
            break
        if observer is not None:
            observer(env, user, loop, rec.t + loop.dt)
    return _result(spec, loop, trace, targets, completion, max_steps)


def perturb_start(loop: Any, env: Any, rad: float, seed: int) -> None:
    """Nudge the arm's start joints by ``rad`` with a sign per joint drawn from ``seed`` (the
    loop then observes the nudged state)."""
    signs = np.random.default_rng([seed, 9]).choice([-1.0, 1.0], size=7)
    env.shift_arm(rad * signs)
    loop.observe(loop.robot.restore(env.snapshot()))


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
        execution=_execution(spec, loop),
        protocol=spec.protocol(loop.config),
    )


def _execution(spec: EpisodeSpec, loop: Any) -> dict[str, Any]:
    from assistron.experiments.smoothness import boundary_jumps

    recs = loop.records
    jumps = boundary_jumps(
        [r.executed[:7] for r in recs], [r.replanned for r in recs], [r.mode.value for r in recs]
    )
    stats = loop.async_stats
    return {
        "execution": spec.execution,
        "simulated_delay": spec.simulated_delay,
        "render_at": spec.render_at,
        "render_scale": spec.render_scale,
        "chunks": sum(r.replanned for r in recs),
        "stalled_periods": sum(r.reason.startswith("robot side holds (planning") for r in recs),
        "starved_ticks": 0 if stats is None else stats.starved_ticks,
        "discarded": 0 if stats is None else stats.discarded_stale + stats.discarded_late,
        "jumps": [round(j, 6) for j in jumps],
    }


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """Write JSON to ``path`` crash-safely (:func:`assistron.util.files.atomic_write_bytes`)."""
    atomic_write_bytes(Path(path), json.dumps(payload).encode())


def result_path(out_dir: Path, key: str) -> Path:
    """Where a sweep keeps the result of episode ``key``."""
    return Path(out_dir) / "episodes" / f"{key}.json"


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
    simulated_delay: str | None = None,
    execution: str = "sync",
    assist_hold_rule: str = "timer",
    perturb_rad: float = 0.0,
    blend_params: Mapping[str, Any] | None = None,
    assist_hold_max_s: float = 10.0,
    tau_it_release: float | None = None,
    intent_handover_s: float | None = None,
) -> list[EpisodeSpec]:
    """The cross product methods x users (x blendings for assist-only methods) x repeats.
    ``blend_params`` are the posterior fusion's (the other blendings run with their own).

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
                        method,
                        user,
                        s,
                        subtasks,
                        b,
                        time_limit_s,
                        initial_prompt,
                        sigma_u_var,
                        assist_hold_s,
                        handover_cooldown_s,
                        simulated_delay,
                        execution,
                        assist_hold_rule,
                        perturb_rad,
                        dict(blend_params or {}) if b == "posterior" else {},
                        assist_hold_max_s,
                        tau_it_release,
                        intent_handover_s=intent_handover_s,
                    )
                    out.append(spec)
    return out
