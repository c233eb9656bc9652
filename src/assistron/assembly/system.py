"""The system builder: one place that assembles Assistron for every entry point.

``assistron run`` (a person), the experiment harness (simulated users), the demo and the policy
server all build what they need here::

    system = build_system(SystemConfig(loop=LoopConfig(method="assistron")), user=make_user)
    system.loop.reset(seed=0)
    record = system.loop.step()
    system.close()

Choosing the robot (``--robot``: :func:`assistron.robots.registry.make_robot`), the policy
backend (:func:`assistron.policies.registry.make_policy` spec), the detector weights, the IK
solver or the device is one field of :class:`SystemConfig` (one CLI flag). The robot's
:class:`~assistron.core.interfaces.RobotSpec` gives the IK model, the forward kinematics and the
safety limits; the policy owns its chunk layout and normalization; nothing here assumes 15 x 32
or a simulation.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from assistron.control.loop import LoopConfig, SharedAutonomyLoop
from assistron.control.methods import get_method
from assistron.core.interfaces import (
    ChunkPolicy,
    Detector,
    KinematicModel,
    Robot,
    RobotSpec,
    UserInterface,
)
from assistron.detector.model import SHIPPED_WEIGHTS
from assistron.errors import ConfigError, MissingFileError, PolicyUnavailableError
from assistron.policies.embedded.policy import DEFAULT_CHECKPOINT
from assistron.teleop.ik import DEFAULT_IK, IK_SOLVERS

_log = logging.getLogger(__name__)
DEFAULT_POLICY = DEFAULT_CHECKPOINT
"""The shipped embedded checkpoint
(:data:`assistron.policies.embedded.policy.DEFAULT_CHECKPOINT`, its backend owns the file)."""
DEFAULT_DETECTOR = SHIPPED_WEIGHTS
"""The shipped detector weights (:data:`assistron.detector.model.SHIPPED_WEIGHTS`)."""


@dataclass(frozen=True)
class Models:
    """Which trained models a system loads: a policy spec (``embedded[:PATH]``,
    ``lerobot:PATH_OR_ID``, ``ws://HOST:PORT``; see :mod:`assistron.policies.registry`) and the
    detector's weights file. ``None``: the shipped default."""

    policy: str | None = None
    detector: str | None = None

    @classmethod
    def resolve(
        cls, policy: str | Path | None = None, detector: str | Path | None = None
    ) -> Models:
        """Check that local files exist now (errors name the fix), before any worker starts."""
        from assistron.policies.registry import parse_policy

        spec = parse_policy(policy)
        if spec.backend in _TRAINS and spec.target is not None:
            if not Path(spec.target).exists():
                raise MissingFileError(
                    f"policy checkpoint {spec.target} not found; train one with "
                    f"{_TRAINS[spec.backend]} or pass --policy {spec.backend} (the shipped one)"
                )
        if detector is not None and not Path(detector).is_file():
            raise MissingFileError(
                f"detector weights {detector} not found; train them with `assistron detector train`"
            )
        return cls(
            None if policy is None else str(spec), None if detector is None else str(detector)
        )


_TRAINS = {
    "embedded": "`assistron policy train`",
    "state": "benchmarks/state_prior.py train (or benchmarks/dagger.py round)",
}
"""Backends whose target is a checkpoint file, and how to make one."""

_CACHE: dict[tuple[str, str], Any] = {}


def load_policy(spec: str | None) -> ChunkPolicy:
    """The policy ``spec`` names (cached per process; remote policies are not cached)."""
    from assistron.policies.registry import make_policy, parse_policy

    parsed = parse_policy(spec)
    if parsed.backend == "remote":
        return make_policy(parsed)
    key = ("policy", str(parsed))
    if key not in _CACHE:
        _CACHE[key] = make_policy(parsed)
    return _CACHE[key]


def load_detector(path: str | Path | None) -> Detector:
    """The interaction detector (shipped weights when ``path`` is None), cached per process."""
    from assistron.detector.model import InteractionDetector

    p = Path(path) if path is not None else DEFAULT_DETECTOR
    if not p.is_file():
        raise MissingFileError(
            f"no interaction-detector weights at {p}: train them with `assistron detector "
            "train` or pass --detector PATH"
        )
    key = ("detector", str(p))
    if key not in _CACHE:
        _CACHE[key] = InteractionDetector.load(p)
    return _CACHE[key]


@dataclass(frozen=True)
class SystemConfig:
    """Everything that picks the parts of a system.

    ``robot``: a ``--robot`` spec (``sim``, ``franka:HOST?...``). ``cameras``: ``NAME=SPEC``
    of a real arm's cameras (``assistron.robots.cameras``). ``render``: read the cameras (None:
    only when a model needs them). ``workspace_fk``: give the safety filter forward kinematics
    of the robot model so its workspace box acts. ``ik_posture_gain``: the teleop DLS pulls its
    null-space motion toward the robot's home posture (1/s; the expert uses the same 0.5).
    Without it the redundant joints of a person's arm drift into their limits within a few
    descents; the authors' teleop QP maximises manipulability and damps joint limits for the
    same reason.
    """

    loop: LoopConfig = field(default_factory=LoopConfig)
    models: Models = field(default_factory=Models)
    robot: str = "sim"
    cameras: tuple[str, ...] = ()
    ik: str = DEFAULT_IK
    render: bool | None = None
    time_limit_s: float = 420.0
    prompt: str = ""
    image_size: int = 224
    workspace_fk: bool = True
    ik_posture_gain: float = 0.5
    # extra inference delay added to every plan in wall time (a DelayModel spec: "0.1",
    # "lognormal:0.1,0.3"): try a deployment's latency before having its GPU
    policy_delay: str | None = None
    # the simulated cameras' size: "full" (every camera at image_size, each consumer resizes)
    # or "consumer" (each camera at the largest size a model of this system reads it at,
    # times render_scale, capped at image_size: render_sizes); a camera no model reads renders
    # at image_size if anything reads it
    render_at: Literal["full", "consumer"] = "full"
    render_scale: float = 2.0

    def __post_init__(self) -> None:
        from assistron.robots.registry import parse_robot

        if self.ik not in IK_SOLVERS:
            raise IK_SOLVERS.unknown(self.ik)
        if not self.time_limit_s > 0:
            raise ConfigError("time_limit_s must be positive (seconds of simulated time)")
        object.__setattr__(self, "robot", str(parse_robot(self.robot)))
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if self.render_at not in ("full", "consumer"):
            raise ConfigError(f"render_at must be 'full' or 'consumer'; got {self.render_at!r}")
        if not (1.0 <= self.render_scale <= 8.0):
            raise ConfigError(
                f"render_scale must be 1..8 (times the consumer's input size); got "
                f"{self.render_scale}"
            )
        if self.policy_delay is not None:
            from assistron.control.execution import DelayModel

            object.__setattr__(self, "policy_delay", str(DelayModel.parse(self.policy_delay)))

    @property
    def needs_policy(self) -> bool:
        from assistron.control.blenders import get_blender

        method = get_method(self.loop.method)
        return method.needs_policy(get_blender(self.loop.blending).uses_policy)

    @property
    def needs_detector(self) -> bool:
        return get_method(self.loop.method).detector


@dataclass
class System:
    """An assembled system: the robot, models, IK, user, the loop that joins them."""

    config: SystemConfig
    robot: Robot
    policy: ChunkPolicy | None
    detector: Detector | None
    ik: Any
    user: UserInterface
    loop: SharedAutonomyLoop
    kinematics: KinematicModel

    @property
    def env(self) -> Any:
        """The simulation's env (``--robot sim`` only: the harness, simulated users, viewers)."""
        env = getattr(self.robot, "env", None)
        if env is None:
            raise AttributeError(f"the robot {self.config.robot!r} is not a simulation")
        return env

    def warm_up(self) -> str | None:
        """One plan and one detector pass on the robot's current observation, before a control
        clock starts, so that their one-time set-up (building the text encoder, the kernels'
        first-call work, the cameras' first frames; 10x a plan's time on a CPU) is not paid on
        the clock, where a loaded machine then starves the first chunk. The loop's own
        generator and state are untouched. Returns why it failed (the loop then holds until the
        policy answers, as on any failure), else None."""
        import numpy as np
        import torch

        from assistron.control.execution import materialize
        from assistron.core.interfaces import ChunkRequest

        obs, loop = self.loop.obs, self.loop
        if obs is None:
            raise RuntimeError("reset the loop before warm_up()")
        obs = materialize(obs)
        try:
            if self.policy is not None:
                request = ChunkRequest(
                    obs,
                    loop.prompt or "warm up",
                    None,
                    loop.config.num_steps,
                    generator=torch.Generator().manual_seed(0),
                )
                self.policy.plan(request)
            if self.detector is not None:
                self.detector.predict(np.asarray(obs["wrist_image"]), True)
        except Exception as exc:  # the loop's own checks report it on the clock
            return f"{type(exc).__name__}: {exc}"
        return None

    def close(self) -> None:
        """Release the planner thread, the robot (its GL renderers, connection, cameras) and
        the user's device."""
        self.loop.close()
        self.robot.close()
        close = getattr(self.user, "close", None)
        if close is not None:
            close()


def build_ik(
    kinematics: KinematicModel, spec: RobotSpec, solver: str = DEFAULT_IK, posture_gain: float = 0.0
) -> Any:
    """Twist -> joint velocity at the robot's TCP (``dls`` or ``mink``) within its velocity
    limits; ``posture_gain`` pulls the redundant motion toward the robot's home posture (DLS)."""
    from assistron.teleop.ik import IKConfig, TwistIK

    cfg = IKConfig(
        site=kinematics.tcp_site,
        dt=spec.dt,
        velocity_limits=spec.velocity_limits,
        posture_gain=posture_gain,
        posture=spec.home,
    )
    return TwistIK(kinematics.model, kinematics.joints, cfg, method=solver)


def robot_safety(loop: LoopConfig, spec: RobotSpec) -> LoopConfig:
    """``loop`` with the robot's limits (``SafetyConfig.for_robot``: joint ranges, velocity and
    acceleration limits, the cell's workspace box), except where the caller set their own. The
    simulated table's are its model's own ranges (its joint 6 is offset from the datasheet's)."""
    from dataclasses import replace

    from assistron.control.safety import SafetyConfig

    safety, default, robot = loop.safety, SafetyConfig(), SafetyConfig.for_robot(spec)
    groups = (
        ("workspace_lower", "workspace_upper"),
        ("position_lower", "position_upper"),
        ("velocity_limits", "acceleration_limits"),
        ("dt",),
    )
    changes = {}
    for names in groups:
        if all(getattr(safety, n) == getattr(default, n) for n in names):
            changes.update({n: getattr(robot, n) for n in names})
    return replace(loop, safety=replace(safety, **changes)) if changes else loop


def policy_schedule(loop: LoopConfig, layout: Any) -> LoopConfig:
    """``loop`` with the re-plan schedule the policy's action space declares (DROID's: 8 steps
    open loop, as openpi's DROID client), in sync (``open_loop_steps``) and async
    (``min_execution_steps`` of AUTO), except where the caller set their own."""
    from dataclasses import replace

    from assistron.control.execution import AsyncConfig
    from assistron.core.action_space import get_action_space

    steps = get_action_space(layout.action_space).replan_steps
    if steps is None:
        return loop
    steps = min(steps, layout.horizon)
    changes: dict[str, Any] = {}
    if loop.open_loop_steps == LoopConfig.open_loop_steps:
        changes["open_loop_steps"] = steps
    if loop.schedule.min_execution_steps == AsyncConfig.min_execution_steps:
        changes["schedule"] = replace(loop.schedule, min_execution_steps=steps)
    return replace(loop, **changes) if changes else loop


def speed_note(layout: Any, loop: LoopConfig, robot: str) -> str | None:
    """A start-up line saying how far the safety filter's joint caps slow this policy's chunks
    (None for a policy in rad/s): the largest model action per joint that runs unscaled."""
    from assistron.core.action_space import get_action_space, model_unit_caps

    space = get_action_space(layout.action_space)
    if space.identity:
        return None
    caps = model_unit_caps(layout.action_space, layout.speed, loop.safety.vmax)
    return (
        f"{layout.action_space} actions at speed {layout.speed:g} on {robot}: the safety filter "
        f"caps the joints at {loop.safety.vmax.min():.3f}-{loop.safety.vmax.max():.3f} rad/s, "
        f"so a step whose |action| exceeds {caps.min():.3f}-{caps.max():.3f} (per joint) runs "
        "slower than the model asked, scaled by cap / |action| with its direction kept; raise "
        "the robot's dynamics factor or lower the speed to run such chunks as planned"
    )


def render_sizes(consumers: list[Any], image_size: int = 224, scale: float = 2.0) -> dict[str, int]:
    """The size each camera renders at so that every consumer (a model with ``image_inputs``:
    observation key -> the pixels it reads) gets at least ``scale`` times its input, capped at
    ``image_size`` (a consumer then downsamples with its own antialiased filter, as it was
    trained on 224-pixel frames downsampled)."""
    sizes: dict[str, int] = {}
    for model in consumers:
        for key, n in dict(getattr(model, "image_inputs", None) or {}).items():
            want = min(int(image_size), int(-(-int(n) * scale // 1)))
            sizes[key] = max(sizes.get(key, 0), want)
    return sizes


def build_robot(
    config: SystemConfig, execution: str | None = None, consumers: list[Any] | None = None
) -> Robot:
    """The robot ``config.robot`` names, with cameras where the method's models (or the caller)
    need them; ``execution``: how the policy's action space wants a real arm to execute;
    ``consumers``: the models that read the cameras (``render_at="consumer"``)."""
    from assistron.robots.registry import RobotContext, make_robot

    cams = config.render
    if cams is None:
        cams = config.needs_policy or config.needs_detector
    sizes = {}
    if config.render_at == "consumer":
        sizes = render_sizes(list(consumers or ()), config.image_size, config.render_scale)
    context = RobotContext(
        render=bool(cams),
        image_size=config.image_size,
        time_limit_s=config.time_limit_s,
        cameras=config.cameras,
        execution=execution,
        camera_sizes=tuple(sorted(sizes.items())),
    )
    return make_robot(config.robot, context)


def build_system(config: SystemConfig, user: Callable[[Robot], UserInterface]) -> System:
    """Assemble policy, detector, robot, IK, safety and loop; ``user(robot)`` makes the user (a
    :class:`~assistron.teleop.person.PersonInput` or a simulated user)."""
    policy = load_policy(config.models.policy) if config.needs_policy else None
    if policy is not None and config.policy_delay is not None:
        from assistron.policies.delayed import DelayedPolicy

        policy = DelayedPolicy(policy, config.policy_delay, seed=config.loop.seed)
    detector = load_detector(config.models.detector) if config.needs_detector else None
    loop_config = config.loop
    execution = None
    if policy is not None:
        from assistron.core.action_space import get_action_space

        execution = get_action_space(policy.layout.action_space).execution
        loop_config = policy_schedule(loop_config, policy.layout)
    robot = build_robot(config, execution, [m for m in (policy, detector) if m is not None])
    try:
        kin = robot.spec.kinematics()
        ik = build_ik(kin, robot.spec, config.ik, config.ik_posture_gain)
        person = user(robot)
        tcp_fn = tcp_position_fn(kin, robot.kinematic_state) if config.workspace_fk else None
        loop = SharedAutonomyLoop(
            robot,
            policy,
            detector,
            person,
            ik,
            config=robot_safety(loop_config, robot.spec),
            prompt=config.prompt,
            tcp_fn=tcp_fn,
        )
    except PolicyUnavailableError as exc:  # a remote policy that is not up yet: say what to do
        robot.close()
        raise ConfigError(
            f"{exc}; start the policy server first (`assistron serve --policy ...` on the GPU "
            "machine) or check --policy"
        ) from exc
    except BaseException:
        robot.close()
        raise
    note = None if policy is None else speed_note(policy.layout, loop.config, config.robot)
    if note is not None:
        _log.warning("%s", note)
    return System(config, robot, policy, detector, ik, person, loop, kin)


def tcp_position_fn(kinematics: KinematicModel, state: Callable[[], Any]) -> Callable[[Any], Any]:
    """Forward kinematics ``q (dof,) -> TCP position (3,)`` of the robot's kinematic model, on
    a scratch ``MjData`` (the robot is untouched), for the safety filter's workspace box.
    ``state()``: the model's coordinates now (the robot's ``kinematic_state``): the full
    ``qpos`` of a scene, or just the arm's joints (then the rest stay at ``qpos0``)."""
    import mujoco
    import numpy as np

    model = kinematics.model
    scratch = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in kinematics.joints])
    site = model.site(kinematics.tcp_site).id

    def fk(q: Any) -> Any:
        now = np.asarray(state(), dtype=np.float64)
        scratch.qpos[:] = now if now.shape == (model.nq,) else model.qpos0
        scratch.qpos[qadr] = q
        mujoco.mj_kinematics(model, scratch)
        return scratch.site_xpos[site].copy()

    return fk
