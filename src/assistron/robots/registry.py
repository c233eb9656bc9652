"""``--robot SPEC``: which arm a system drives, one string everywhere (like ``--policy``).

::

    sim                          the simulated table (default)
    franka:HOST[?OPTIONS]        a Franka Research 3 / Panda through franky-control (libfranka's
                                 protocol): a physical arm's FCI address, or franky-sim's

Options of ``franka`` (``&``-separated, e.g. ``franka:172.16.0.2?arm=fr3&dynamics=0.1``):
``arm`` (fr3; panda needs a franky built for the Panda's older robot server), ``dynamics``
(franky's relative dynamics factor, 0 < f <= 1), ``realtime`` (ignore | enforce: a real-time
kernel, see ``docs/robots.md``), ``execution`` (auto | velocity | position: DROID's joint
position targets; auto = what the policy's action space declares), ``gripper`` (on | off),
``homing`` (on | off: home the hand at connect), ``torque`` / ``force`` (collision thresholds,
Nm / N), ``grasp_force`` (N), ``gripper_speed`` (m/s), ``camera_age`` (the oldest camera frame
the loop may use, s), ``state_age`` (the longest the arm's clock may stand still, s).

A backend is a loader ``(target, options, context) -> Robot``; the built-in ones are imported
only when named (franky is needed only for ``franka``). A new robot: a module with its backend
class, its spec registered in :mod:`assistron.core.robot_specs` (or beside it), one
``_BACKENDS.add`` line here (or :func:`register_robot_backend` from outside); ``docs/robots.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from urllib.parse import parse_qsl

from assistron.core.interfaces import Robot
from assistron.errors import ConfigError
from assistron.util.options import options_help
from assistron.util.registry import Registry

__all__ = [
    "RobotContext",
    "RobotTarget",
    "make_robot",
    "parse_robot",
    "register_robot_backend",
    "robot_backend_names",
    "robot_help",
]


@dataclass(frozen=True)
class RobotContext:
    """What the system asks of any robot beyond its spec: ``render`` the cameras (the models or
    the recording read them), at ``image_size`` pixels (the policy's input, letterboxed),
    ``time_limit_s`` of an episode (the simulation ends it), ``cameras`` (``NAME=SPEC`` of
    ``--camera``, real arms only), ``execution``: how the policy's action space says a real arm
    executes it (``velocity`` | ``position``: :mod:`assistron.robots.franka_motion`; None: no
    policy, velocity), ``camera_sizes`` (observation key -> pixels: the simulated table renders
    that camera at that size, the size its consumers read; others at ``image_size``)."""

    render: bool = True
    image_size: int = 224
    time_limit_s: float = 420.0
    cameras: tuple[str, ...] = ()
    execution: str | None = None
    camera_sizes: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class RobotTarget:
    """A parsed spec: ``backend``, ``target`` (a host; None for ``sim``) and ``options``."""

    backend: str
    target: str | None = None
    options: Mapping[str, str] = field(default_factory=dict)

    def __str__(self) -> str:
        out = self.backend if self.target is None else f"{self.backend}:{self.target}"
        if self.options:
            out += "?" + "&".join(f"{k}={v}" for k, v in self.options.items())
        return out


Loader = Callable[[str | None, Mapping[str, str], RobotContext], Robot]
_BACKENDS: Registry[Loader] = Registry("robot backend")


def _sim(target: str | None, options: Mapping[str, str], context: RobotContext) -> Robot:
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.robot import SimRobot

    if target or options:
        raise ConfigError(f"--robot sim takes no host or options; got {target!r} {dict(options)}")
    if context.cameras:
        raise ConfigError("--camera is for a real arm; the simulated table renders its own")
    env = SceneRecoveryEnv(
        EnvConfig(
            render_exterior=context.render,
            render_wrist=context.render,
            image_size=context.image_size,
            max_episode_seconds=context.time_limit_s,
            lazy_images=True,
            camera_sizes=dict(context.camera_sizes),
        )
    )
    return SimRobot(env)


def _franka(target: str | None, options: Mapping[str, str], context: RobotContext) -> Robot:
    from assistron.robots.franka import connect_franka

    return connect_franka(target, options, context)


_BACKENDS.add("sim", _sim, "the simulated table")
_BACKENDS.add("franka", _franka, "franka:HOST[?K=V&...]: a Franka FR3 through franky-control")


def robot_help() -> str:
    """The ``--robot`` help of every entry point, generated from the backends and the
    options' dataclass (``docs/robots.md`` has more)."""
    from assistron.robots.franka_options import FrankaOptions

    return f"{_BACKENDS.help_text(default='sim')}; franka options: {options_help(FrankaOptions)}"


def register_robot_backend(name: str) -> Callable[[Loader], Loader]:
    """Decorator: register ``loader`` as robot backend ``name``."""
    return _BACKENDS.register(name)


def robot_backend_names() -> tuple[str, ...]:
    return _BACKENDS.names()


def parse_robot(spec: str | RobotTarget | None) -> RobotTarget:
    """Parse ``--robot`` (see the module docstring); None or '' is ``sim``."""
    if isinstance(spec, RobotTarget):
        return spec
    text = (spec or "sim").strip()
    head, sep, rest = text.partition(":")
    if head not in robot_backend_names():
        known = ", ".join(robot_backend_names())
        raise ConfigError(f"unknown robot backend {head!r} in {text!r}; use one of {known}")
    target, _, query = rest.partition("?")
    if sep and not target:
        raise ConfigError(f"{text!r} names no host: e.g. {head}:172.16.0.2")
    try:
        options = dict(parse_qsl(query, strict_parsing=bool(query)))
    except ValueError as exc:
        raise ConfigError(f"bad options in {text!r}: write ?key=value&key=value") from exc
    return RobotTarget(head, target or None, options)


def make_robot(spec: str | RobotTarget | None, context: RobotContext | None = None) -> Robot:
    """The robot a spec names, connected and ready (``context``: see :class:`RobotContext`)."""
    parsed = parse_robot(spec)
    loader = _BACKENDS.get(parsed.backend)
    return loader(parsed.target, parsed.options, context or RobotContext())
