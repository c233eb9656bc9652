"""The loop itself (see :mod:`assistron.control.loop`): :class:`SharedAutonomyLoop`."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch

from assistron.control.arbitration import (
    CLOCK_HOLDS,
    Arbiter,
    ArbitrationDecision,
    ArbitrationInputs,
    detector_can_matter,
    user_is_active,
)
from assistron.control.blenders import make_blender
from assistron.control.execution import (
    AsyncChunks,
    AsyncStats,
    DelayModel,
    SimulatedPlanner,
    ThreadPlanner,
    materialize,
)
from assistron.control.loop.robot_side import RobotSide
from assistron.control.loop.types import LoopConfig, PlanEvent, StepRecord, TickDecision
from assistron.control.safety import SafetyFilter
from assistron.core.interfaces import (
    ChunkPolicy,
    ChunkRequest,
    Detector,
    Guidance,
    Mode,
    Robot,
    RobotStep,
    UserInput,
    UserInterface,
    check_chunk,
)
from assistron.errors import (
    PolicyOutputError,
    PolicyUnavailableError,
    RobotConnectionError,
    RobotError,
)

_log = logging.getLogger(__name__)

__all__ = ["SharedAutonomyLoop"]


class SharedAutonomyLoop(RobotSide):
    """Algorithm 1 on a :class:`~assistron.core.interfaces.Robot` (the MuJoCo table,
    :class:`assistron.sim.robot.SimRobot`, or a real arm of :mod:`assistron.robots`).

    ``policy``: a :class:`~assistron.core.interfaces.ChunkPolicy` (it owns its chunk layout and the
    normalization of the user's command). ``ik``: anything with ``solve(state, twist) ->
    (dof,)`` rad/s (``teleop.ik.TwistIK`` on the robot's kinematic model; it gets
    ``robot.kinematic_state()``). ``tcp_fn``: forward kinematics for the safety workspace box.
    Build a whole system with :func:`assistron.assembly.system.build_system`.
    """

    def __init__(
        self,
        robot: Robot,
        policy: ChunkPolicy | None,
        detector: Detector | None,
        user: UserInterface,
        ik: Any,
        config: LoopConfig | None = None,
        prompt: str = "",
        tcp_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.config = cfg = config or LoopConfig()
        self.method = cfg.method_spec
        self.blender = make_blender(cfg.blending, cfg.blend_params)
        cfg.check_parts(robot, policy, detector)
        self.dof = int(robot.spec.dof)
        self.robot, self.policy, self.detector, self.user = robot, policy, detector, user
        self.ik = ik
        self.initial_prompt = prompt
        self.arbiter = Arbiter(cfg.arbitration, prompt=prompt)
        self.safety = SafetyFilter(cfg.safety, fk=tcp_fn)
        self.dt = 1.0 / cfg.control_hz
        self.hold_s = cfg.safety.watchdog_periods * cfg.safety.dt
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.plan_latency_s = 0.0
        self.records: list[StepRecord] = []  # the latest LoopConfig.keep_records ticks
        self.ticks = 0  # control periods since reset (records may keep only the latest)
        self.events: list[str] = []
        self.keep_chunks = False  # record every ASSIST chunk (smoothness analysis)
        self.chunks: list[np.ndarray] = []
        self.on_plan: Callable[[PlanEvent], None] | None = None  # e.g. a Rerun logger
        self.explain_plans = False  # also plan the unguided chunk of every guided one
        self.obs: Mapping[str, Any] | None = None
        self._q_target: np.ndarray | None = None  # the robot's position-servo target, if any
        self.info: dict[str, Any] = {}
        self.faults: tuple[str, ...] = ()
        self.done = False
        self._planner = self._make_planner() if cfg.execution == "async" else None
        self._sync_delay = (
            DelayModel.parse(cfg.simulated_delay)
            if cfg.execution == "sync" and cfg.simulated_delay is not None
            else None
        )
        self._delay_rng = np.random.default_rng(cfg.seed)
        self._clear_state(gripper=0.0)

    def _make_planner(self) -> Any:
        cfg = self.config
        if cfg.simulated_delay is None:
            return ThreadPlanner(nice=cfg.schedule.planner_nice)
        return SimulatedPlanner(DelayModel.parse(cfg.simulated_delay), self.dt, seed=cfg.seed)

    @property
    def async_stats(self) -> AsyncStats | None:
        """What asynchronous execution did this episode (None when synchronous)."""
        return None if self._async is None else self._async.stats

    def close(self) -> None:
        """Stop the planner thread of asynchronous execution (idempotent)."""
        if self._planner is not None:
            self._planner.close()
            self._planner = None

    # ------------------------------------------------------------------ running
    def _clear_state(self, gripper: float) -> None:
        self._chunk: np.ndarray | None = None
        self._idx = 0
        self._chunk_mode: Mode | None = None
        self._pending_intent: float | None = None
        self._qd_prev = np.zeros(self.dof)
        self._gripper_cmd = gripper
        self._time = 0.0
        self._starved = False
        self._async = None
        if self._planner is not None:
            self._planner.cancel()
            self._async = AsyncChunks(self.config.schedule, self._planner, self.dt)

    def _take(self, step: RobotStep) -> None:
        self.obs, self.info, self.faults = step.observation, dict(step.info), step.faults
        self._q_target = step.position_target
        self.done = bool(step.terminated or step.truncated)

    def observe(self, step: RobotStep) -> None:
        """Take ``step`` as the robot's latest (the robot was put in a state from outside, e.g.
        :meth:`assistron.sim.robot.SimRobot.restore`); the loop's own state is kept."""
        self._take(step)

    def start_from(self, step: RobotStep, gripper: float) -> None:
        """Begin an episode from a state the robot was put in (a frozen start state): its
        observation, with ``gripper`` as the gripper command in force (the loop's and the
        arbiter's; a grasp of a wide object reads below 0.5 on the fingers). Call after
        :meth:`reset`."""
        self._take(step)
        self._gripper_cmd = float(gripper)
        self.arbiter.cached_grip = 1.0 if gripper >= 0.5 else 0.0

    def reset(self, seed: int | None = None, options: dict | None = None) -> Mapping[str, Any]:
        """Reset the robot and the loop state; returns the first observation."""
        self._take(self.robot.reset(seed=seed, options=options))
        self.done = False
        self.records.clear()
        self.ticks = 0
        self.events.clear()
        self.chunks.clear()
        self._clear_state(float(np.asarray(self.obs["gripper_position"]).reshape(-1)[0]))
        self.arbiter = Arbiter(self.config.arbitration, prompt=self.initial_prompt)
        self.safety = SafetyFilter(self.config.safety, fk=self.safety.fk)
        return self.obs

    @property
    def prompt(self) -> str:
        """The instruction in force."""
        return self.arbiter.prompt

    def _event(self, message: str, events: list[str]) -> None:
        events.append(message)
        self.events.append(f"t={self._time:.2f}s: {message}")

    def _read_user(self, obs: Mapping[str, Any], now: float) -> tuple[UserInput, bool]:
        """The user's input and whether the device delivered (a failure latches the e-stop)."""
        last = self.records[-1].mode if self.records else None
        try:
            return self.user.read(obs, now, last), True
        except Exception as exc:  # a device failure must stop the arm, not crash the run
            return UserInput(estop=True, message=f"user input failed: {exc}"), False

    def _estop_latch(self, user: UserInput, events: list[str]) -> None:
        """One latched e-stop for every method, at the safety layer: set by the e-stop button or
        a device failure, cleared only by the person's explicit reset (``UserInput.reset``)."""
        if user.reset and (self.safety.estopped or self.arbiter.estopped) and not user.estop:
            try:
                self.robot.recover()
            except RobotError as exc:
                self._event(
                    f"the robot could not recover ({exc}); the e-stop stays latched", events
                )
                return
            self.safety.reset()
            self.arbiter.reset()
            self._event("e-stop cleared by the person (reset)", events)
        if user.estop and not self.safety.estopped:
            self._latch(user.message or "e-stop pressed", events)

    def _latch(self, reason: str, events: list[str]) -> None:
        """Latch the e-stop and stop the arm now (a real arm brakes at once)."""
        self.safety.estop(reason)
        self._event("e-stop latched: press reset to resume", events)
        try:
            self.robot.hold()
        except RobotError as exc:
            self._event(f"robot: could not stop the arm ({exc})", events)

    def _user_qd(self, twist: np.ndarray, events: list[str]) -> np.ndarray | None:
        if not np.any(twist != 0):
            return None
        qd = np.asarray(self.ik.solve(self.robot.kinematic_state(), twist), dtype=np.float64)
        if qd.shape != (self.dof,) or not np.all(np.isfinite(qd)):
            self._event("IK returned an invalid joint velocity; ignoring the command", events)
            return None
        return qd

    def step(self) -> StepRecord:
        """One control tick (Algorithm 1's loop body); returns the logged record."""
        if self.obs is None:
            raise RuntimeError("call reset() before step()")
        obs, events, now = self.obs, [], self._time
        # Gripper *state* for Algorithm 1 is the executed gripper command, binarized (as the
        # authors' code does): a grasp on a wide object (the avocado) stops the fingers at
        # ~0.25 "closed", so the measured opening would never close the discrepancy.
        q_grip = 1.0 if self._gripper_cmd >= 0.5 else 0.0
        q = np.asarray(obs["joint_position"], dtype=np.float64).reshape(-1)
        user, delivered = self._read_user(obs, now)
        if user.message:
            self._event(user.message, events)
        self._estop_latch(user, events)
        qd_user = self._user_qd(np.asarray(user.twist, dtype=np.float64), events)
        if self.method.arbitrated:
            tick = self._arbitrated(obs, q_grip, qd_user, user, events)
        else:
            tick = self._direct(qd_user, user, delivered)
        if self.faults:  # e.g. a stale camera: hold the arm this tick, like a stale policy
            tick = self._held(tick, events)
        if tick.replanned and self._sync_delay is not None:
            if not self._stall_for_planning():
                return self.records[-1]
            now, q = self._time, np.asarray(self.obs["joint_position"], dtype=np.float64)
        if tick.fresh:
            self.safety.heartbeat(now)
        hold = self.faults[0] if self.faults else None  # a robot fault stops at once
        safe = self.safety.filter(
            tick.action, q, self._qd_prev, now, q_target=self._q_target, hold=hold
        )
        return self._actuate(now, tick, qd_user, safe, events)

    def _held(self, tick: TickDecision, events: list[str]) -> TickDecision:
        for fault in self.faults:
            self._event(f"robot: {fault}; holding the arm", events)
        self._chunk = None  # the chunk was planned for a view we no longer trust
        action = np.concatenate([np.zeros(self.dof), [self._gripper_cmd]])
        return TickDecision(
            action,
            tick.mode,
            f"holding: {self.faults[0]}",
            p_it=tick.p_it,
            i_ia=tick.i_ia,
            i_user=tick.i_user,
            fresh=False,
        )

    def _actuate(self, now, tick: TickDecision, qd_user, safe, events) -> StepRecord:
        """Send the filtered command to the robot and log the tick (a robot that is gone ends
        the run once the tick is logged)."""
        for v in safe.violations:
            if v.kind in ("nonfinite", "stale", "estop", "workspace"):
                self._event(f"safety: {v.message}", events)
        executed = np.asarray(safe.command, dtype=np.float64)
        gone = None
        try:
            self._take(self.robot.act(executed, self.hold_s))
        except RobotConnectionError as exc:
            gone = exc
            self._event(f"robot: {exc}", events)
        except RobotError as exc:  # a reflex or control error: stop, latch, wait for reset
            self._event(f"robot error: {exc}", events)
            self._latch(f"robot error: {exc}", events)
            executed = np.concatenate([np.zeros(self.dof), [self._gripper_cmd]])
        self._gripper_cmd = float(executed[self.dof])
        self._qd_prev = executed[: self.dof].copy()
        self._time += self.dt
        record = self._record(now, tick, qd_user, executed, safe.violations, events)
        self._keep(record)
        if gone is not None:
            self.done = True
            raise gone
        if self.info.get("termination_reason"):
            self._event(f"episode ended: {self.info['termination_reason']}", events)
        return record

    def _keep(self, record: StepRecord) -> None:
        self.records.append(record)
        self.ticks += 1
        keep = self.config.keep_records
        if keep is not None and len(self.records) > 2 * keep:  # amortized: trim by halves
            del self.records[:-keep]
        if keep is not None and len(self.events) > 2 * keep:
            del self.events[:-keep]

    def _record(self, now, tick: TickDecision, qd_user, executed, violations, events) -> StepRecord:
        return StepRecord.of_tick(
            now, tick, self.prompt, qd_user, executed, violations, events, self.info, self.obs
        )

    # ------------------------------------------------------------------ methods
    def _direct(self, qd_user: np.ndarray | None, user: UserInput, delivered: bool) -> TickDecision:
        """No arbitration: the user's IK command and buttons go straight to the robot."""
        if self.safety.estopped:
            action = np.concatenate([np.zeros(self.dof), [self._gripper_cmd]])
            return TickDecision(action, Mode.STOP, "e-stop latched", fresh=delivered)
        if user.gripper is not None:
            self._gripper_cmd = float(user.gripper)
        qd = np.zeros(self.dof) if qd_user is None else qd_user
        action = np.concatenate([qd, [self._gripper_cmd]])
        return TickDecision(
            action, Mode.ASSIST, "direct joystick", i_user=qd_user is not None, fresh=delivered
        )

    def _p_it(self, obs, q_grip: float, qd_user, user: UserInput, events) -> float | None:
        """``p_it`` when it can change the mode (:func:`~assistron.control.arbitration.
        detector_can_matter`; always, if ``detector_every_step``), else None."""
        if self.detector is None or not self.method.detector:
            return None
        active = self.method.joystick and user_is_active(qd_user, user.gripper)
        cache = self.arbiter.cache_after(self._pending_intent)
        matters = detector_can_matter(
            cache, q_grip, bool(user.talk or user.estop or active), self.config.arbitration.eps
        )
        if not (matters or self.config.detector_every_step):
            return None
        return self._predict(obs, q_grip, events, "no automatic handover this tick")

    def _predict(self, obs, q_grip: float, events: list[str], otherwise: str) -> float | None:
        """The detector's ``p_it`` on the wrist view; None (and an event saying ``otherwise``)
        when it fails or returns something outside [0, 1]: a broken detector never stops the
        loop."""
        try:
            p = float(self.detector.predict(np.asarray(obs["wrist_image"]), q_grip < 0.5))  # type: ignore[union-attr]
        except Exception as exc:
            _log.exception("interaction detector failed")
            self._event(f"detector failed ({exc}); {otherwise}", events)
            return None
        if not 0.0 <= p <= 1.0:  # also NaN
            self._event(f"detector returned p_it = {p}; {otherwise}", events)
            return None
        return p

    def _arbitrated(self, obs, q_grip: float, qd_user, user: UserInput, events) -> TickDecision:
        """Algorithm 1: the arbiter picks the mode, the policy (and blender) the motion."""
        p_it = self._p_it(obs, q_grip, qd_user, user, events)
        if not self.method.joystick:  # voice only: the user never takes the joystick
            qd_user, user_gripper = None, None
        else:
            user_gripper = user.gripper
        prior_qd = None
        if self.config.arbitration.assist_hold_rule not in CLOCK_HOLDS:
            p_it, prior_qd = self._agree_inputs(obs, q_grip, p_it, qd_user, user, events)
        d = self.arbiter.step(
            ArbitrationInputs(
                p_it=p_it,
                q_grip=q_grip,
                user_command=qd_user,
                user_gripper=user_gripper,
                talk_button=user.talk,
                estop=user.estop,
                vla_grip_intent=self._pending_intent,
                transcript=user.transcript,
                prior_qd=prior_qd,
            )
        )
        self._pending_intent = None
        if d.prompt_changed:
            self._chunk = None
            self._event(f"new prompt: {d.prompt!r}", events)
        self._starved = False
        try:
            act = self._act_async if self._async is not None else self._act
            qd, gripper, replanned = act(d, obs, qd_user)
            fresh = not self._starved  # waiting for a first chunk: the planner has not delivered
        except (PolicyOutputError, PolicyUnavailableError) as exc:  # hold still, keep going
            self._event(str(exc), events)
            self._chunk = None
            if self._async is not None:
                self._async.invalidate()
            qd, gripper, replanned, fresh = np.zeros(self.dof), d.gripper_command, False, False
        action = np.concatenate([qd, [gripper]])
        return TickDecision(action, d.mode, d.reason, replanned, p_it, d.i_ia, d.i_user, fresh)

    def _agree_inputs(self, obs, q_grip, p_it, qd_user, user: UserInput, events):
        """A hold rule's inputs on a hold step (``arbitration.HOLD_RULES``): ``p_it`` (the
        detector run even where it could not trigger a handover) and, for the ``agree`` rules,
        the prior's own unguided joint velocity (mean of the steps a chunk executes); (p_it,
        None) on other steps."""
        active = user_is_active(qd_user, user.gripper)
        if self.policy is None or user.talk or not self.arbiter.in_hold(active):
            return p_it, None
        if p_it is None and self.detector is not None:
            p_it = self._predict(obs, q_grip, events, "the ASSIST hold goes on")
        if self.config.arbitration.assist_hold_rule == "contact":
            return p_it, None
        try:
            request = ChunkRequest(
                obs, self.prompt, None, self.config.num_steps, generator=self.generator
            )
            chunk = self._plan(request)
        except (PolicyOutputError, PolicyUnavailableError) as exc:
            self._event(f"{exc}; the ASSIST hold goes on", events)
            return p_it, None
        return p_it, chunk[: self.config.open_loop_steps, :7].mean(axis=0)

    def _act(self, d: ArbitrationDecision, obs, qd_user) -> tuple[np.ndarray, float, bool]:
        """Joint velocity, gripper command and whether a chunk was planned, for decision ``d``."""
        method, gripper = self.method, d.gripper_command
        if d.query_vla and not method.assist_only:
            replanned = self._ensure_chunk(Mode.AUTO, obs, None, self.config.open_loop_steps)
            step = self._chunk[self._idx]
            self._idx += 1
            if replanned:
                self._pending_intent = float(self._chunk[-1, self.dof])
            if method.vla_gripper:  # full authority (the voice-only baseline)
                gripper = float(np.clip(step[self.dof], 0.0, 1.0))
            return step[: self.dof], gripper, replanned
        if d.use_shared and qd_user is not None and not self.blender.uses_policy:
            return qd_user, gripper, False  # pi_shared = the user's command: no VLA in the loop
        if d.use_shared and qd_user is not None:
            replanned = self._ensure_chunk(
                Mode.ASSIST, obs, self._guidance(qd_user), self.config.assist_replan_steps
            )
            qd = self._chunk[self._idx][: self.dof]
            self._idx += 1
            return qd, gripper, replanned
        self._chunk = None  # VOICE / STOP, an idle user in ASSIST, AUTO in the assist-only ablation
        return np.zeros(self.dof), gripper, False

    def _guidance(self, qd_user: np.ndarray, start: int = 0) -> Guidance:
        cfg = self.config
        return Guidance(
            qd_user, cfg.sigma_u_var, blender=cfg.blending, params=cfg.blend_params, start=start
        )

    # ------------------------------------------------------------------ asynchronous execution
    def _act_async(self, d: ArbitrationDecision, obs, qd_user) -> tuple[np.ndarray, float, bool]:
        """:meth:`_act` with real-time chunking (:mod:`assistron.control.execution`): the next step
        of the
        chunk in execution; planning runs beside the tick and is spliced in when it arrives."""
        gripper, chunks = d.gripper_command, self._async
        assert chunks is not None
        if d.query_vla and not self.method.assist_only:
            mode, command = Mode.AUTO, None
        elif d.use_shared and qd_user is not None and self.blender.uses_policy:
            mode, command = Mode.ASSIST, qd_user
        else:  # VOICE / STOP, an idle person in ASSIST, the direct blend: no VLA chunk
            chunks.invalidate()
            hold = d.use_shared and qd_user is not None
            return (qd_user if hold else np.zeros(self.dof)), gripper, False
        q = np.asarray(obs["joint_position"], dtype=np.float64).reshape(-1)

        def submit(prefix: np.ndarray | None, delay: int) -> tuple[Any, ChunkRequest]:
            cfg = self.config
            guidance = None if command is None else self._guidance(command, start=delay)
            request = ChunkRequest(
                materialize(obs, getattr(self.policy, "observation_keys", None)),
                self.prompt,
                guidance,
                cfg.num_steps,
                generator=self.generator,
                prefix=prefix,
                inference_delay=delay,
                execution_horizon=cfg.schedule.execution_horizon,
            )
            return self._plan, request

        step, replanned = chunks.step(mode, self.prompt, q, self.ticks, submit)
        if replanned:
            self._new_chunk(mode, chunks)
        if step is None:
            self._starved = True
            return np.zeros(self.dof), gripper, replanned
        if mode is Mode.AUTO and self.method.vla_gripper:
            gripper = float(np.clip(step[self.dof], 0.0, 1.0))
        return step[: self.dof], gripper, replanned

    def _new_chunk(self, mode: Mode, chunks: AsyncChunks) -> None:
        """A chunk came in: the VLA's gripper intent (AUTO), the smoothness record, viewers."""
        chunk = chunks.chunk
        assert chunk is not None
        self.plan_latency_s = chunks.stats.latencies_s[-1]
        if mode is Mode.AUTO:
            self._pending_intent = float(chunk[-1, self.dof])
        if self.keep_chunks and mode is Mode.ASSIST:
            self.chunks.append(chunk[:, : self.dof].copy())
        if self.on_plan is not None:
            self.on_plan(PlanEvent(self._time, mode, self.prompt, chunk.copy(), None))

    def _ensure_chunk(self, mode: Mode, obs, guidance: Guidance | None, every: int) -> bool:
        """Re-plan when there is no chunk, the mode changed, or ``every`` steps ran."""
        if self._chunk is not None and self._chunk_mode is mode and self._idx < every:
            return False
        assert self.policy is not None
        t0 = time.perf_counter()
        noise = None
        if self.explain_plans and guidance is not None:  # same noise for both chunks
            lay = self.policy.layout
            noise = torch.randn((lay.horizon, lay.action_dim), generator=self.generator)
        request = ChunkRequest(
            obs, self.prompt, guidance, self.config.num_steps, noise=noise, generator=self.generator
        )
        self._chunk = self._plan(request)
        self.plan_latency_s = time.perf_counter() - t0
        self._chunk_mode, self._idx = mode, 0
        if self.keep_chunks and mode is Mode.ASSIST:
            self.chunks.append(self._chunk[:, : self.dof].copy())
        if self.on_plan is not None:
            self._notify_plan(request, mode)
        return True

    def _plan(self, request: ChunkRequest) -> np.ndarray:
        """The policy's chunk, checked; any failure becomes a PolicyOutputError (hold still)."""
        try:
            chunk = self.policy.plan(request)  # type: ignore[union-attr]
        except (PolicyOutputError, PolicyUnavailableError):
            raise
        except Exception as exc:  # a policy bug must not crash the control loop
            _log.exception("policy failed")
            raise PolicyOutputError(
                f"policy failed ({type(exc).__name__}: {exc}); holding the arm still"
            ) from exc
        return check_chunk(chunk, self.policy.layout)  # type: ignore[union-attr]

    def _notify_plan(self, request: ChunkRequest, mode: Mode) -> None:
        unguided = None
        if request.noise is not None:
            plain = ChunkRequest(
                request.observation, request.prompt, None, request.num_steps, noise=request.noise
            )
            unguided = self.policy.plan(plain)  # type: ignore[union-attr]
        event = PlanEvent(
            self._time, mode, request.prompt, self._chunk.copy(), request.guidance, unguided
        )
        self.on_plan(event)  # type: ignore[misc]

    def run(self, max_steps: int, progress: bool = False) -> list[StepRecord]:
        """Step until the episode ends or ``max_steps`` ticks (with a tqdm bar if asked)."""
        self.done = False
        steps = range(max_steps)
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc="control steps", unit="step")
        for _ in steps:
            self.step()
            if self.done:
                break
        return self.records
