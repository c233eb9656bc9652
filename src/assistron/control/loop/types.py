"""The loop's vocabulary: its settings (:class:`LoopConfig`), what a method decides each tick
(:class:`TickDecision`), the chunks it plans (:class:`PlanEvent`) and one tick's log row
(:class:`StepRecord`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from assistron.control.arbitration import ArbitrationConfig
from assistron.control.blenders import make_blender
from assistron.control.execution import AsyncConfig, DelayModel
from assistron.control.methods import Method, get_method
from assistron.control.safety import SafetyConfig
from assistron.core.interfaces import SIGMA_U_VAR, Guidance, Mode
from assistron.errors import ConfigError

__all__ = ["LoopConfig", "PlanEvent", "StepRecord", "TickDecision", "robot_time"]


@dataclass
class LoopConfig:
    """Loop settings; defaults follow the paper and DROID (15 Hz, 8 chunk steps open-loop).

    ``method``: a registered :class:`~assistron.control.methods.Method` name. ``blending`` and
    ``blend_params``: the fusion used in ASSIST (:mod:`assistron.control.blenders`).
    """

    method: str = "assistron"
    blending: str = "posterior"
    blend_params: Mapping[str, Any] = field(default_factory=dict)
    open_loop_steps: int = 8
    assist_replan_steps: int = 2
    num_steps: int = 10
    # Sigma_u of the paper, (rad/s)^2 per joint in physical units (interfaces.SIGMA_U_VAR: near
    # the authors' full trust in u; docs/calibration.md says how it was chosen)
    sigma_u_var: float = SIGMA_U_VAR
    control_hz: float = 15.0
    seed: int = 0
    # run the detector every tick (for the p_it log and plots) or only when it can matter:
    # I_ia needs |cached VLA gripper - q_grip| > eps, so otherwise p_it is not needed
    detector_every_step: bool = True
    arbitration: ArbitrationConfig = field(default_factory=ArbitrationConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    # "sync": a tick that needs a chunk plans it (Algorithm 1 run step by step; the behaviour
    # fixture and the experiments' default); "async": real-time chunking, the tick never waits
    # (assistron.control.execution; assistron run's default). ``simulated_delay``: planning
    # takes that long in simulated time (a DelayModel spec, seeded: the experiments' results do
    # not depend on the machine): async, the chunk arrives that many periods later; sync, the
    # tick that plans stalls and the robot side coasts meanwhile. None: async plans in a worker
    # thread (wall time), sync plans instantly in simulated time.
    execution: Literal["sync", "async"] = "sync"
    schedule: AsyncConfig = field(default_factory=AsyncConfig)
    simulated_delay: str | None = None
    # how many of the latest tick records ``loop.records`` keeps (None: all, for the
    # experiments' metrics); ``assistron run`` streams every tick to its JSON-lines log and
    # keeps a bounded window, so an hour-long run does not grow with its records
    keep_records: int | None = None

    def __post_init__(self) -> None:
        self.method = get_method(self.method).name
        self.blending = make_blender(self.blending, self.blend_params).name
        for name in ("open_loop_steps", "assist_replan_steps", "num_steps"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be >= 1")
        if not (self.sigma_u_var > 0 and math.isfinite(self.sigma_u_var)):
            raise ConfigError("sigma_u_var must be positive and finite (rad/s)^2")
        if self.execution not in ("sync", "async"):
            raise ConfigError(f"execution must be 'sync' or 'async'; got {self.execution!r}")
        if self.simulated_delay is not None:
            self.simulated_delay = str(DelayModel.parse(self.simulated_delay))
        if self.keep_records is not None and int(self.keep_records) < 1:
            raise ConfigError("keep_records must be >= 1 (or None to keep every tick's record)")

    def check_parts(self, robot: Any, policy: Any, detector: Any) -> None:
        """Raise ValueError (naming the fix) when the parts cannot run this configuration."""
        uses_policy = make_blender(self.blending, self.blend_params).uses_policy
        if self.method_spec.needs_policy(uses_policy) and policy is None:
            raise ConfigError(f"method {self.method!r} needs a policy (pass --policy ...)")
        if self.method_spec.detector and detector is None:
            raise ConfigError(
                f"method {self.method!r} needs an interaction detector (--detector PATH)"
            )
        if policy is not None and self.open_loop_steps > policy.layout.horizon:
            raise ConfigError(
                f"open_loop_steps {self.open_loop_steps} exceeds the policy's chunk horizon "
                f"{policy.layout.horizon}; lower --open-loop-steps"
            )
        dof = int(robot.spec.dof)
        if self.safety.dof != dof:
            raise ConfigError(
                f"the safety limits are for {self.safety.dof} joints but the robot "
                f"{robot.spec.name!r} has {dof}; build them with SafetyConfig.for_robot"
            )
        if policy is not None and policy.layout.executed_dims < dof + 1:
            raise ConfigError(
                f"the policy executes {policy.layout.executed_dims} dims; the robot "
                f"{robot.spec.name!r} needs {dof} joint velocities and a gripper"
            )

    @property
    def method_spec(self) -> Method:
        """The method's descriptor."""
        return get_method(self.method)


@dataclass(frozen=True)
class TickDecision:
    """What the method decided this tick, before safety: the command and why.

    ``p_it`` is None when the detector was not evaluated (it could not change the mode).
    ``fresh``: the command's producer (the device, the policy) delivered this tick; only then
    does the safety watchdog get a heartbeat, so a stalled producer stops the arm within
    ``SafetyConfig.watchdog_periods`` control periods.
    """

    action: np.ndarray
    mode: Mode
    reason: str
    replanned: bool = False
    p_it: float | None = None
    i_ia: bool = False
    i_user: bool = False
    fresh: bool = True


@dataclass(frozen=True)
class PlanEvent:
    """A chunk the loop just planned, for viewers and analysis (``SharedAutonomyLoop.on_plan``).

    ``chunk``: executed actions (H, 8) in robot units. ``guidance``: the user's command it was
    fused with (None in AUTO). ``unguided``: the VLA's own chunk from the same noise, when the
    loop was asked to compute it (``explain_plans``; it costs one more denoising)."""

    t: float
    mode: Mode
    prompt: str
    chunk: np.ndarray
    guidance: Guidance | None
    unguided: np.ndarray | None = None


@dataclass
class StepRecord:
    """One control tick of the log (also the row of the per-step JSON log)."""

    t: float
    mode: Mode
    p_it: float | None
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
    robot_time: float | None = None  # a real arm's own clock when it was observed (s)

    @classmethod
    def of_tick(
        cls,
        now: float,
        tick: TickDecision,
        prompt: str,
        qd_user: np.ndarray | None,
        executed: np.ndarray,
        violations: Any,
        events: list[str],
        info: Mapping[str, Any],
        obs: Mapping[str, Any] | None,
    ) -> StepRecord:
        """The record of a tick: its decision, the command executed after safety (its
        ``violations``), the episode's success flags and the arm's clock in ``obs``."""
        return cls(
            t=now,
            mode=tick.mode,
            p_it=tick.p_it,
            i_ia=tick.i_ia,
            i_user=tick.i_user,
            prompt=prompt,
            reason=tick.reason,
            user_qd=None if qd_user is None else qd_user.tolist(),
            action=[float(x) for x in tick.action],
            executed=executed.tolist(),
            replanned=tick.replanned,
            violations=[v.message for v in violations],
            events=events,
            success=dict(info.get("success", {})),
            robot_time=robot_time(obs),
        )

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["mode"] = str(self.mode.value)
        return d


def robot_time(obs: Mapping[str, Any] | None) -> float | None:
    """The arm's clock in ``obs`` (a real arm reports it; the simulation does not)."""
    value = None if obs is None else obs.get("robot_time")
    return None if value is None else float(value)
