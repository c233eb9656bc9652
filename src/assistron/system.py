"""The system builder: one place that assembles Assistron for every entry point.

``assistron run`` (a person), the experiment harness (simulated users), the demo and the policy
server all build what they need here::

    system = build_system(SystemConfig(loop=LoopConfig(method="assistron")), user=make_user)
    system.loop.reset(seed=0)
    record = system.loop.step()
    system.close()

Choosing the policy backend (:func:`assistron.policies.registry.make_policy` spec), the
detector weights, the IK solver or the device is one field of :class:`SystemConfig` (one CLI
flag). The policy owns its chunk layout and normalization; nothing here assumes 15 x 32.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from assistron.errors import ConfigError, MissingFileError, PolicyUnavailableError
from assistron.interfaces import ChunkPolicy, Detector, UserInterface
from assistron.loop import LoopConfig, SharedAutonomyLoop
from assistron.methods import get_method

PACKAGE = Path(__file__).resolve().parent
DEFAULT_POLICY = PACKAGE / "policies" / "checkpoints" / "embedded.pt"
DEFAULT_DETECTOR = PACKAGE / "detector" / "weights" / "dual_96.pt"
IK_SOLVERS: tuple[str, ...] = ("dls", "mink")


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
        if spec.backend == "embedded" and spec.target is not None:
            if not Path(spec.target).exists():
                raise MissingFileError(
                    f"policy checkpoint {spec.target} not found; train one with "
                    "`assistron policy train` or pass --policy embedded (the shipped one)"
                )
        if detector is not None and not Path(detector).is_file():
            raise MissingFileError(
                f"detector weights {detector} not found; train them with `assistron detector train`"
            )
        return cls(
            None if policy is None else str(spec), None if detector is None else str(detector)
        )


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

    ``render``: render the cameras (None: only when a model needs them). ``workspace_fk``:
    give the safety filter forward kinematics of the robot model so its workspace box acts.
    ``ik_posture_gain``: the teleop DLS pulls its null-space motion toward the home posture
    (1/s; the expert uses the same 0.5). Without it the redundant joints of a person's arm
    drift into their limits within a few descents (measured: a simulated user's drawer descent
    put joints 5 and 7 at their limits in 20 s and never opened the drawer; with 0.5 it opened
    in 15 s); the authors' teleop QP maximises manipulability and damps joint limits for the
    same reason.
    """

    loop: LoopConfig = field(default_factory=LoopConfig)
    models: Models = field(default_factory=Models)
    ik: Literal["dls", "mink"] = "dls"
    render: bool | None = None
    time_limit_s: float = 420.0
    prompt: str = ""
    image_size: int = 224
    workspace_fk: bool = True
    ik_posture_gain: float = 0.5

    def __post_init__(self) -> None:
        if self.ik not in IK_SOLVERS:
            raise ConfigError(f"unknown IK solver {self.ik!r}; choose from {', '.join(IK_SOLVERS)}")
        if not self.time_limit_s > 0:
            raise ConfigError("time_limit_s must be positive (seconds of simulated time)")

    @property
    def needs_policy(self) -> bool:
        from assistron.blenders import get_blender

        method = get_method(self.loop.method)
        return method.needs_policy(get_blender(self.loop.blending).uses_policy)

    @property
    def needs_detector(self) -> bool:
        return get_method(self.loop.method).detector


@dataclass
class System:
    """An assembled system: robot (env), models, IK, user, the loop that joins them."""

    config: SystemConfig
    env: Any
    policy: ChunkPolicy | None
    detector: Detector | None
    ik: Any
    user: UserInterface
    loop: SharedAutonomyLoop

    def close(self) -> None:
        """Release the env's offscreen GL renderers and the user's device (idempotent)."""
        self.env.close()
        close = getattr(self.user, "close", None)
        if close is not None:
            close()


def build_ik(env: Any, solver: str = "dls", posture_gain: float = 0.0) -> Any:
    """Twist -> joint velocity at the TCP of the scene's Franka (``dls`` or ``mink``);
    ``posture_gain`` pulls the redundant motion toward the scene's home posture (DLS)."""
    from assistron.sim import scene as S
    from assistron.teleop.ik import IKConfig, TwistIK

    posture = tuple(float(x) for x in S.HOME_QPOS)
    cfg = IKConfig(site=S.TCP_SITE, posture_gain=posture_gain, posture=posture)
    return TwistIK(env.model, S.ARM_JOINTS, cfg, method=solver)


def build_env(config: SystemConfig) -> Any:
    """The MuJoCo table, with cameras where the method's models (or the caller) need them,
    rendered only on the ticks that read them (``EnvConfig.lazy_images``)."""
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    cams = config.render
    if cams is None:
        cams = config.needs_policy or config.needs_detector
    return SceneRecoveryEnv(
        EnvConfig(
            render_exterior=cams, render_wrist=cams, image_size=config.image_size,
            max_episode_seconds=config.time_limit_s, lazy_images=True,
        )
    )  # fmt: skip


def cell_safety(loop: LoopConfig, env: Any) -> LoopConfig:
    """``loop`` with the safety limits of the simulated cell: the robot model's own joint
    ranges (the scene's Franka has joint 6 at [-1.66, 2.11] rad and joint 4 up to -0.4, not the
    datasheet's [-0.02, 3.75] and -0.07: datasheet limits blocked joint 6 below 0.03 rad while
    the model allows -1.66) and the cell's workspace box (``sim.scene.WORKSPACE_*``), unless the
    caller set limits or a box of their own."""
    from dataclasses import replace

    from assistron.safety import SafetyConfig
    from assistron.sim import scene as S

    safety, default, changes = loop.safety, SafetyConfig(), {}
    if (safety.workspace_lower, safety.workspace_upper) == (
        default.workspace_lower, default.workspace_upper,
    ):  # fmt: skip
        changes.update(workspace_lower=S.WORKSPACE_LOWER, workspace_upper=S.WORKSPACE_UPPER)
    if (safety.position_lower, safety.position_upper) == (
        default.position_lower, default.position_upper,
    ):  # fmt: skip
        base = getattr(env, "unwrapped", env)
        changes.update(position_lower=tuple(float(x) for x in base.q_low),
                       position_upper=tuple(float(x) for x in base.q_high))  # fmt: skip
    return replace(loop, safety=replace(safety, **changes)) if changes else loop


def build_system(config: SystemConfig, user: Callable[[Any], UserInterface]) -> System:
    """Assemble policy, detector, env, IK, safety and loop; ``user(env)`` makes the user (a
    :class:`~assistron.teleop.person.PersonInput` or a simulated user)."""
    policy = load_policy(config.models.policy) if config.needs_policy else None
    detector = load_detector(config.models.detector) if config.needs_detector else None
    env = build_env(config)
    try:
        ik = build_ik(env, config.ik, config.ik_posture_gain)
        person = user(env)
        tcp_fn = tcp_position_fn(env) if config.workspace_fk else None
        loop = SharedAutonomyLoop(
            env, policy, detector, person, ik, config=cell_safety(config.loop, env),
            prompt=config.prompt, tcp_fn=tcp_fn,
        )  # fmt: skip
    except PolicyUnavailableError as exc:  # a remote policy that is not up yet: say what to do
        env.close()
        raise ConfigError(
            f"{exc}; start the policy server first (`assistron serve --policy ...` on the GPU "
            "machine) or check --policy"
        ) from exc
    except BaseException:
        env.close()
        raise
    return System(config, env, policy, detector, ik, person, loop)


def tcp_position_fn(env: Any) -> Callable[[Any], Any]:
    """Forward kinematics ``q (7,) -> TCP position (3,)`` of the robot model, on a scratch
    ``MjData`` (the simulation is untouched), for the safety filter's workspace box."""
    import mujoco
    import numpy as np

    from assistron.sim import scene as S

    model = env.model
    scratch = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in S.ARM_JOINTS])
    site = model.site(S.TCP_SITE).id

    def fk(q: Any) -> Any:
        scratch.qpos[:] = env.data.qpos
        scratch.qpos[qadr] = q
        mujoco.mj_kinematics(model, scratch)
        return scratch.site_xpos[site].copy()

    return fk
