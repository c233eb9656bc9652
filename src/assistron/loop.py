"""The shared-autonomy loop: Algorithm 1 of the paper, one call of :meth:`step` per control tick.

``pi_sys = (1 - I_int) pi_vla + I_int pi_shared`` (Eq. assistron). Each tick:

1. read the robot (images, joints, gripper) and the user's device (twist, buttons, talk);
2. ``p_it = f_theta(I_wrist)`` from the interaction detector (close-/open-detector by gripper);
3. the user's twist -> joint velocity by differential IK -> ``u`` repeated over H, in the
   policy's normalized space (``teleop.measurement``);
4. the :class:`~assistron.arbitration.Arbiter` decides AUTO / ASSIST / VOICE / STOP;
5. AUTO: execute the VLA chunk open-loop for ``open_loop_steps`` (8 of 15, as DROID clients do),
   then re-plan; the chunk's last gripper value is cached as the VLA's gripper intent.
   ASSIST: ``pi_shared`` -- posterior-guided denoising (or a baseline blend) with the newest
   ``u``, re-planned every ``assist_replan_steps``; an idle user in ASSIST means hold still.
   VOICE / STOP: hold still;
6. the :class:`~assistron.safety.SafetyFilter` clips every command before the robot sees it.

The scene-recovery baselines of Sec. 5.1 are ``method="direct"`` (the user's IK command and
buttons go straight to the robot) and ``method="vla"`` (voice only: the VLA has full authority,
gripper included). The blending ablation of Sec. 5.2 is ``assist_only=True`` (the robot moves
only while the user commands) with ``blending`` in posterior / linear / diffusion / direct.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from assistron import blending as blend
from assistron.arbitration import (
    Arbiter,
    ArbitrationConfig,
    ArbitrationInputs,
    Mode,
    user_is_active,
)
from assistron.flow import sample
from assistron.guidance import Jacobian, guided_sample
from assistron.safety import SafetyConfig, SafetyFilter

METHODS = ("assistron", "direct", "vla")
BLENDINGS = ("posterior", "linear", "diffusion", "direct")


class PolicyOutputError(RuntimeError):
    """The policy returned NaN/Inf or a chunk of the wrong shape."""


class ChunkPolicy(Protocol):
    """What the loop needs from a flow-matching VLA (the embedded policy, or an adapter for
    openpi / LeRobot pi0.5 that converts their time convention with ``assistron.flow``)."""

    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> Any: ...

    def velocity_fn(self, features: Any) -> Callable[[torch.Tensor, float], torch.Tensor]: ...

    def sample_noise(
        self, batch: int | None = None, generator: torch.Generator | None = None
    ) -> torch.Tensor: ...

    def unnormalize(self, chunk: torch.Tensor) -> torch.Tensor: ...


class Detector(Protocol):
    """``p_it`` from the wrist image, routed by gripper state (paper Sec. 3)."""

    def predict(self, wrist_image: np.ndarray, gripper_open: bool) -> float: ...


class UserInterface(Protocol):
    """A person or a simulated user: a twist, gripper buttons, push-to-talk, and speech."""

    def read(
        self, observation: Mapping[str, Any], now: float, mode: str | None = None
    ) -> UserInput:
        """This tick's input; ``mode`` is what the screen shows (last tick's mode)."""
        ...


@dataclass(frozen=True)
class UserInput:
    """One reading of the user. ``twist``: base-frame (6,) m/s, rad/s (zeros = idle).
    ``gripper``: A -> 1.0 / B -> 0.0 this tick, else None. ``talk``: push-to-talk held.
    ``transcript``: the prompt heard from the last utterance, once available. ``estop``."""

    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    gripper: float | None = None
    talk: bool = False
    transcript: str | None = None
    estop: bool = False
    message: str | None = None  # e.g. "gamepad disconnected"


@dataclass
class LoopConfig:
    """Loop settings; defaults follow the paper and DROID (15 Hz, H = 15, 8 steps open-loop)."""

    method: str = "assistron"
    blending: str = "posterior"
    assist_only: bool = False
    open_loop_steps: int = 8
    assist_replan_steps: int = 2
    num_steps: int = 10
    jacobian: Jacobian = "identity"
    max_weight: float | None = None
    # Sigma_u of the paper, (rad/s)^2 per joint in physical units. The authors' code has none (full
    # trust in u); 0.005 (std 0.07 rad/s, about the jitter of a held stick through IK) keeps a
    # Bayesian blend while letting the user move a confident VLA prior (docs/design-notes.md).
    sigma_u_var: float = 0.005
    linear_alpha: float = 0.5
    gamma: float = 0.5
    control_hz: float = 15.0
    seed: int = 0
    # run the detector every tick (for the p_it log and plots) or only when it can matter:
    # I_ia needs |cached VLA gripper - q_grip| > eps, so otherwise p_it is not needed
    detector_every_step: bool = True
    arbitration: ArbitrationConfig = field(default_factory=ArbitrationConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose from {METHODS}")
        if self.blending not in BLENDINGS:
            raise ValueError(f"unknown blending {self.blending!r}; choose from {BLENDINGS}")
        for name in ("open_loop_steps", "assist_replan_steps", "num_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1")
        if not (self.sigma_u_var > 0 and math.isfinite(self.sigma_u_var)):
            raise ValueError("sigma_u_var must be positive and finite (rad/s)^2")


class ChunkPlanner:
    """Samples action chunks from a :class:`ChunkPolicy`: unguided (AUTO) or fused with the
    user's measurement (ASSIST, ``pi_shared``), and returns executed actions in robot units."""

    def __init__(self, policy: ChunkPolicy, config: LoopConfig) -> None:
        self.policy = policy
        self.config = config
        self.generator = torch.Generator().manual_seed(config.seed)
        self.last_latency_s = 0.0

    def plan(
        self,
        observation: Mapping[str, Any],
        prompt: str,
        measurement: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> np.ndarray:
        """A chunk (H, 8): 7 joint velocities (rad/s) + gripper (0 open .. 1 closed)."""
        cfg = self.config
        t0 = time.perf_counter()
        features = self.policy.encode(observation, prompt)
        velocity = self.policy.velocity_fn(features)
        noise = self.policy.sample_noise(generator=self.generator)
        if measurement is None:
            with torch.no_grad():
                chunk = sample(velocity, noise, cfg.num_steps)
        else:
            u, sigma = measurement
            measured = torch.isfinite(sigma)
            if cfg.blending == "posterior":
                chunk = guided_sample(
                    velocity, noise, u, sigma, cfg.num_steps, cfg.jacobian, cfg.max_weight
                )
            elif cfg.blending == "linear":
                with torch.no_grad():
                    vla = sample(velocity, noise, cfg.num_steps)
                chunk = blend.linear_blend(vla, u, cfg.linear_alpha, mask=measured)
            elif cfg.blending == "diffusion":
                with torch.no_grad():
                    chunk = blend.diffusion_assist(
                        velocity, noise, u, cfg.gamma, cfg.num_steps, mask=measured
                    )
            else:  # direct: execute u on the measured dims, nothing from the VLA
                chunk = torch.where(measured, u, torch.zeros_like(u))
        actions = self.policy.unnormalize(chunk.detach()).cpu().numpy().astype(np.float64)
        self.last_latency_s = time.perf_counter() - t0
        if actions.ndim != 2 or actions.shape[1] != 8:
            raise PolicyOutputError(
                f"policy chunk has shape {actions.shape}; expected (H, 8) executed actions"
            )
        if not np.all(np.isfinite(actions)):
            raise PolicyOutputError("policy returned NaN/Inf actions; holding the arm still")
        return actions


@dataclass
class StepRecord:
    """One control tick of the log (also the row of the per-step JSON log)."""

    t: float
    mode: str
    p_it: float
    i_ia: bool
    i_user: bool
    prompt: str
    reason: str
    user_qd: list[float] | None
    action: list[float]
    executed: list[float]
    replanned: bool
    violations: list[str]
    events: list[str]
    success: dict[str, bool] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class SharedAutonomyLoop:
    """Algorithm 1 on a Gymnasium robot (the MuJoCo scene by default; a real-robot adapter
    exposes the same ``reset``/``step`` and observation keys).

    ``ik``: anything with ``solve(qpos, twist) -> (7,) rad/s`` (``teleop.ik.TwistIK``).
    ``qpos_fn`` returns the full ``qpos`` the IK needs (default: ``env.unwrapped.data.qpos``).
    ``normalizer``: the policy's action normalizer (``scale`` = gain, see teleop.measurement).
    """

    def __init__(
        self,
        env: Any,
        policy: ChunkPolicy | None,
        detector: Detector | None,
        user: UserInterface,
        ik: Any,
        normalizer: Any = None,
        config: LoopConfig | None = None,
        prompt: str = "",
        horizon: int = 15,
        action_dim: int = 32,
        qpos_fn: Callable[[], np.ndarray] | None = None,
        tcp_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.config = config or LoopConfig()
        cfg = self.config
        needs_policy = cfg.method in ("assistron", "vla") and not (
            cfg.assist_only and cfg.blending == "direct"
        )
        if needs_policy and policy is None:
            raise ValueError(f"method {cfg.method!r} needs a policy (pass --policy CHECKPOINT)")
        if cfg.method == "assistron" and detector is None and not cfg.assist_only:
            raise ValueError("method 'assistron' needs an interaction detector (--detector PATH)")
        self.env = env
        self.planner = ChunkPlanner(policy, cfg) if policy is not None else None
        self.detector = detector
        self.user = user
        self.ik = ik
        self.normalizer = normalizer
        self.horizon, self.action_dim = horizon, action_dim
        self.initial_prompt = prompt
        self.arbiter = Arbiter(cfg.arbitration, prompt=prompt)
        self.safety = SafetyFilter(cfg.safety, fk=tcp_fn)
        self.qpos_fn = qpos_fn or (lambda: np.asarray(env.unwrapped.data.qpos))
        self.dt = 1.0 / cfg.control_hz
        self.records: list[StepRecord] = []
        self.events: list[str] = []
        self._chunk: np.ndarray | None = None
        self._idx = 0
        self._chunk_mode: Mode | None = None
        self._pending_intent: float | None = None
        self._qd_prev = np.zeros(7)
        self._gripper_cmd = 0.0
        self._time = 0.0
        self.obs: dict[str, Any] | None = None
        self.info: dict[str, Any] = {}
        self.done = False
        self.keep_chunks = False  # record every ASSIST chunk (smoothness analysis)
        self.chunks: list[np.ndarray] = []

    # ------------------------------------------------------------------ running
    def reset(self, seed: int | None = None, options: dict | None = None) -> dict[str, Any]:
        """Reset the robot and the loop state; returns the first observation."""
        self.obs, self.info = self.env.reset(seed=seed, options=options)
        self.records.clear()
        self.events.clear()
        self.chunks.clear()
        self._chunk, self._idx, self._chunk_mode, self._pending_intent = None, 0, None, None
        self._qd_prev = np.zeros(7)
        self._gripper_cmd = float(np.asarray(self.obs["gripper_position"]).reshape(-1)[0])
        self._time = 0.0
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

    def _user_qd(self, twist: np.ndarray, events: list[str]) -> np.ndarray | None:
        if not np.any(twist != 0):
            return None
        qd = np.asarray(self.ik.solve(self.qpos_fn(), twist), dtype=np.float64)
        if qd.shape != (7,) or not np.all(np.isfinite(qd)):
            self._event("IK returned an invalid joint velocity; ignoring the command", events)
            return None
        return qd

    def _measurement(self, qd: np.ndarray):
        from assistron.teleop.measurement import user_measurement

        return user_measurement(
            qd,
            horizon=self.horizon,
            action_dim=self.action_dim,
            normalizer=self.normalizer,
            sigma_u_var=self.config.sigma_u_var,
        )

    def step(self) -> StepRecord:
        """One control tick (Algorithm 1's loop body); returns the logged record."""
        if self.obs is None:
            raise RuntimeError("call reset() before step()")
        cfg, obs, events = self.config, self.obs, []
        now = self._time
        # Gripper *state* for Algorithm 1 is the executed gripper command, binarized (as the
        # authors' code does): a grasp on a wide object (the avocado) stops the fingers at
        # ~0.25 "closed", so the measured opening would never close the discrepancy.
        q_grip = 1.0 if self._gripper_cmd >= 0.5 else 0.0
        q = np.asarray(obs["joint_position"], dtype=np.float64).reshape(-1)
        try:
            user = self.user.read(obs, now, self.records[-1].mode if self.records else None)
        except Exception as exc:  # a device failure must stop the arm, not crash the run
            user = UserInput(estop=True, message=f"user input failed: {exc}")
        if user.message:
            self._event(user.message, events)
        qd_user = self._user_qd(np.asarray(user.twist, dtype=np.float64), events)

        if cfg.method == "direct":
            action, mode, reason, replanned = self._direct(qd_user, user)
            p_it, i_ia, i_user = float("nan"), False, qd_user is not None
        else:
            action, mode, reason, replanned, p_it, i_ia, i_user = self._arbitrated(
                obs, q_grip, qd_user, user, events
            )

        self.safety.heartbeat(now)
        safe = self.safety.filter(action, q, self._qd_prev, now)
        for v in safe.violations:
            if v.kind in ("nonfinite", "stale", "estop", "workspace"):
                self._event(f"safety: {v.message}", events)
        executed = np.asarray(safe.command, dtype=np.float64)
        self._gripper_cmd = float(executed[7])
        self.obs, _, terminated, truncated, self.info = self.env.step(executed.astype(np.float32))
        self._qd_prev = executed[:7].copy()
        self._time += self.dt
        record = StepRecord(
            t=now,
            mode=mode,
            p_it=p_it,
            i_ia=i_ia,
            i_user=i_user,
            prompt=self.prompt,
            reason=reason,
            user_qd=None if qd_user is None else qd_user.tolist(),
            action=[float(x) for x in action],
            executed=executed.tolist(),
            replanned=replanned,
            violations=[v.message for v in safe.violations],
            events=events,
            success=dict(self.info.get("success", {})),
        )
        self.records.append(record)
        self.done = bool(terminated or truncated)
        if self.info.get("termination_reason"):
            self._event(f"episode ended: {self.info['termination_reason']}", events)
        return record

    # ------------------------------------------------------------------ methods
    def _direct(self, qd_user, user: UserInput):
        if user.gripper is not None:
            self._gripper_cmd = float(user.gripper)
        qd = np.zeros(7) if qd_user is None else qd_user
        mode = Mode.STOP.value if user.estop else Mode.ASSIST.value
        return np.concatenate([qd, [self._gripper_cmd]]), mode, "direct joystick", False

    def _arbitrated(self, obs, q_grip: float, qd_user, user: UserInput, events: list[str]):
        cfg = self.config
        gripper_open = q_grip < 0.5
        cache = self.arbiter.cache_after(self._pending_intent)
        can_trigger = abs(cache - q_grip) > cfg.arbitration.eps
        # p_it matters only through I_ia, and only when nothing else decides the mode: an
        # active user (I_user = 1 gives I_int = 1 whatever I_ia is), push-to-talk or an e-stop
        user_decides = user.talk or user.estop or (
            cfg.method != "vla" and user_is_active(qd_user, user.gripper)
        )
        if (
            self.detector is not None
            and cfg.method == "assistron"
            and ((can_trigger and not user_decides) or cfg.detector_every_step)
        ):
            p_it = float(self.detector.predict(np.asarray(obs["wrist_image"]), gripper_open))
            p_log = p_it
        else:
            p_it, p_log = 0.0, float("nan")  # not evaluated: cannot change I_ia this tick
        if cfg.method == "vla":  # voice only: the user never takes the joystick
            qd_user, user_gripper = None, None
        else:
            user_gripper = user.gripper
        inputs = ArbitrationInputs(
            p_it=p_it,
            q_grip=q_grip,
            user_command=qd_user,
            user_gripper=user_gripper,
            talk_button=user.talk,
            estop=user.estop,
            vla_grip_intent=self._pending_intent,
            transcript=user.transcript,
        )
        self._pending_intent = None
        d = self.arbiter.step(inputs)
        if d.prompt_changed:
            self._chunk = None
            self._event(f"new prompt: {d.prompt!r}", events)
        replanned = False
        qd = np.zeros(7)
        gripper = d.gripper_command
        try:
            if d.query_vla and not (cfg.assist_only and cfg.method == "assistron"):
                replanned = self._ensure_chunk(Mode.AUTO, obs, None, cfg.open_loop_steps)
                step = self._chunk[self._idx]
                self._idx += 1
                qd = step[:7]
                if replanned:
                    self._pending_intent = float(self._chunk[-1, 7])
                if cfg.method == "vla":
                    gripper = float(np.clip(step[7], 0.0, 1.0))  # full authority (baseline)
            elif d.use_shared and qd_user is not None and cfg.blending == "direct":
                qd = qd_user  # pi_shared = the user's command: no VLA in the loop
            elif d.use_shared and qd_user is not None:
                meas = self._measurement(qd_user)
                replanned = self._ensure_chunk(Mode.ASSIST, obs, meas, cfg.assist_replan_steps)
                qd = self._chunk[self._idx][:7]
                self._idx += 1
            else:  # VOICE / STOP, an idle user in ASSIST, or AUTO in the assist-only ablation
                self._chunk = None
        except PolicyOutputError as exc:
            self._event(str(exc), events)
            self._chunk = None
            qd = np.zeros(7)
        action = np.concatenate([qd, [gripper]])
        return action, d.mode.value, d.reason, replanned, p_log, d.i_ia, d.i_user

    def _ensure_chunk(self, mode: Mode, obs, measurement, every: int) -> bool:
        """Re-plan when there is no chunk, the mode changed, or ``every`` steps ran."""
        if self._chunk is not None and self._chunk_mode is mode and self._idx < every:
            return False
        assert self.planner is not None
        self._chunk = self.planner.plan(obs, self.prompt, measurement)
        self._chunk_mode, self._idx = mode, 0
        if self.keep_chunks and mode is Mode.ASSIST:
            self.chunks.append(self._chunk[:, :7].copy())
        return True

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
