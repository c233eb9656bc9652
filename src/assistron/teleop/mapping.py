"""Gamepad layout and the pure map from stick/trigger/button readings to a twist.

Layout (paper Appendix "The Setup of Scene Recovery Experiment", an Xbox gamepad): the left stick,
left trigger and left bumper translate, the right stick, right trigger and right bumper rotate;
"A" grasps, "B" releases, holding "X" activates voice commands. Default indices are those of
pygame 2 / SDL2's joystick API for an Xbox 360 pad; other pads remap with a TOML file
(``default_map.toml``, :func:`load_gamepad_map`). Output: ``twist = [vx, vy, vz, wx, wy, wz]`` in
the robot *base* frame (x forward, y left, z up), m/s and rad/s about the base axes (right-hand
rule), the world-aligned twist ``mj_jacSite`` relates to joint velocities; ``view_yaw_deg``
rotates the stick directions about z for the operator's stance, per-axis signs flip inverted
axes. :mod:`assistron.teleop.ik` can instead read the twist in the TCP frame. The indices, their
source and the stick-to-twist directions are in ``docs/decisions.md``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from assistron.errors import ConfigError, MissingFileError

GRIPPER_CLOSE = 1.0
"""Gripper command for "A" (grasp): DROID convention, 0 open .. 1 closed (docs/architecture.md)."""
GRIPPER_OPEN = 0.0
"""Gripper command for "B" (release)."""

AXIS_NAMES = ("left_x", "left_y", "left_trigger", "right_x", "right_y", "right_trigger")
BUTTON_NAMES = ("a", "b", "x", "y", "lb", "rb")
#: E-stop and reset: read when the device reports them (a pad with fewer buttons still works).
SAFETY_BUTTONS = ("back", "start")
SIGNED_AXES = ("left_x", "left_y", "right_x", "right_y")

# Largest index accepted from a config file. SDL reports at most a few dozen axes/buttons on
# real pads; larger values are almost certainly typos.
MAX_INDEX = 63
# Largest speed limits accepted from a config file (m/s, rad/s): no arm moves its tool faster,
# and far larger values overflow the twist arithmetic (a full stick would give a zero twist).
MAX_SPEED_LIMIT = 10.0


class GamepadMapError(ConfigError):
    """A gamepad map (or its TOML file) is invalid: unknown key, bad index, bad value.

    A :class:`~assistron.errors.ConfigError` (so also a ``ValueError``): the CLI prints it
    without a traceback."""


@dataclass(frozen=True)
class AxisMap:
    """Axis indices of the physical controls (SDL2 joystick API, Xbox 360 defaults)."""

    left_x: int = 0
    left_y: int = 1
    left_trigger: int = 2
    right_x: int = 3
    right_y: int = 4
    right_trigger: int = 5


@dataclass(frozen=True)
class ButtonMap:
    """Button indices of the physical controls (SDL2 joystick API, Xbox 360 defaults)."""

    a: int = 0  # grasp
    b: int = 1  # release
    x: int = 2  # hold to talk
    y: int = 3  # unused by the paper; reserved
    lb: int = 4  # +z
    rb: int = 5  # +yaw
    back: int = 6  # e-stop: latches, the arm holds still
    start: int = 7  # reset: clears a latched e-stop (a deliberate press)


@dataclass(frozen=True)
class AxisSigns:
    """Multipliers (+1 or -1) applied to raw stick readings so that right/up become positive.

    SDL reports stick *up* as -1, hence the default -1 for both vertical axes.
    """

    left_x: float = 1.0
    left_y: float = -1.0
    right_x: float = 1.0
    right_y: float = -1.0


@dataclass(frozen=True)
class GamepadMap:
    """Gamepad layout, deadzones and speed limits (defaults: Xbox 360 pad under SDL2).

    ``deadzone`` is radial on each stick and rescaled (output ramps from 0 at the deadzone edge
    to 1 at full deflection); ``trigger_deadzone`` is the same on the 0..1 trigger travel.
    ``trigger_rest``/``trigger_full`` are the raw readings of a released/fully pressed trigger.
    The linear (angular) part of the twist is clipped to ``max_linear_speed`` m/s
    (``max_angular_speed`` rad/s) in Euclidean norm; both must lie in
    (0, :data:`MAX_SPEED_LIMIT`]. Every value must be finite (NaN/inf are rejected, never
    clamped), and ``trigger_full - trigger_rest`` must be finite and non-zero.
    """

    name: str = "Xbox 360 Controller"
    axes: AxisMap = field(default_factory=AxisMap)
    buttons: ButtonMap = field(default_factory=ButtonMap)
    signs: AxisSigns = field(default_factory=AxisSigns)
    deadzone: float = 0.15
    trigger_deadzone: float = 0.05
    trigger_rest: float = -1.0
    trigger_full: float = 1.0
    max_linear_speed: float = 0.15
    max_angular_speed: float = 0.6
    view_yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        groups = ((self.axes, AXIS_NAMES), (self.buttons, BUTTON_NAMES + SAFETY_BUTTONS))
        for group, names in groups:
            for n in names:
                v = getattr(group, n)
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_INDEX:
                    raise GamepadMapError(
                        f"{type(group).__name__}.{n} = {v!r}: index must be an int in "
                        f"0..{MAX_INDEX}"
                    )
        axis_idx = [getattr(self.axes, n) for n in AXIS_NAMES]
        if len(set(axis_idx)) != len(axis_idx):
            raise GamepadMapError(f"two controls share an axis index: {self.axes}")
        used = [getattr(self.buttons, n) for n in ("a", "b", "x", "lb", "rb", "back", "start")]
        if len(set(used)) != len(used):
            raise GamepadMapError(f"two used buttons share an index: {self.buttons}")
        for n in SIGNED_AXES:
            if getattr(self.signs, n) not in (1.0, -1.0):
                raise GamepadMapError(f"signs.{n} must be +1 or -1, got {getattr(self.signs, n)}")
        for n in ("deadzone", "trigger_deadzone"):
            v = getattr(self, n)
            if not 0.0 <= v < 1.0:
                raise GamepadMapError(f"{n} must be in [0, 1), got {v}")
        for n in ("max_linear_speed", "max_angular_speed"):
            v = getattr(self, n)
            if not (math.isfinite(v) and 0.0 < v <= MAX_SPEED_LIMIT):
                raise GamepadMapError(
                    f"{n} must be a positive finite number <= {MAX_SPEED_LIMIT}, got {v}"
                )
        span = self.trigger_full - self.trigger_rest
        if not (math.isfinite(self.trigger_rest) and math.isfinite(self.trigger_full)) or (
            span == 0.0 or not math.isfinite(span)
        ):
            raise GamepadMapError(
                "trigger_rest and trigger_full must be finite and differ by a finite amount, got "
                f"{self.trigger_rest} and {self.trigger_full}"
            )
        if not math.isfinite(self.view_yaw_deg):
            raise GamepadMapError("view_yaw_deg must be finite")

    @property
    def min_axes(self) -> int:
        """Number of axes a device must report for this map."""
        return 1 + max(getattr(self.axes, n) for n in AXIS_NAMES)

    @property
    def min_buttons(self) -> int:
        """Number of buttons a device must report for this map."""
        return 1 + max(getattr(self.buttons, n) for n in BUTTON_NAMES)


DEFAULT_MAP = GamepadMap()

_TOP_KEYS = {f.name for f in fields(GamepadMap)} - {"axes", "buttons", "signs"}
_SECTIONS: dict[str, type] = {"axes": AxisMap, "buttons": ButtonMap, "signs": AxisSigns}


def gamepad_map_from_dict(cfg: Mapping[str, Any], base: GamepadMap = DEFAULT_MAP) -> GamepadMap:
    """Build a map from a (TOML-shaped) dict, overriding ``base``; unknown keys are errors.

    Accepted layout: top-level scalars (``name``, ``deadzone``, ``max_linear_speed``, ...) and
    the tables ``[axes]``, ``[buttons]``, ``[signs]``; a ``[gamepad]`` table may hold the
    top-level scalars instead.
    """
    cfg = dict(cfg)
    if "gamepad" in cfg:
        inner = cfg.pop("gamepad")
        if not isinstance(inner, Mapping):
            raise GamepadMapError("[gamepad] must be a table")
        overlap = set(inner) & set(cfg)
        if overlap:
            raise GamepadMapError(f"keys given both in [gamepad] and at top level: {overlap}")
        cfg.update(inner)
    top: dict[str, Any] = {}
    sections: dict[str, Any] = {}
    for key, value in cfg.items():
        if key in _SECTIONS:
            if not isinstance(value, Mapping):
                raise GamepadMapError(f"[{key}] must be a table, got {type(value).__name__}")
            cls = _SECTIONS[key]
            allowed = {f.name for f in fields(cls)}
            unknown = set(value) - allowed
            if unknown:
                raise GamepadMapError(
                    f"unknown key(s) {sorted(unknown)} in [{key}]; allowed: {sorted(allowed)}"
                )
            conv = _as_sign if key == "signs" else _as_index
            try:
                sections[key] = replace(
                    getattr(base, key), **{k: conv(v, f"{key}.{k}") for k, v in value.items()}
                )
            except (TypeError, ValueError) as exc:
                raise GamepadMapError(str(exc)) from exc
        elif key in _TOP_KEYS:
            top[key] = value
        else:
            raise GamepadMapError(
                f"unknown key {key!r}; allowed: {sorted(_TOP_KEYS | set(_SECTIONS))}"
            )
    for key, value in top.items():
        if key == "name":
            if not isinstance(value, str):
                raise GamepadMapError("name must be a string")
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise GamepadMapError(f"{key} must be a number, got {value!r}")
        else:
            try:
                top[key] = float(value)
            except OverflowError as exc:  # TOML integers may have any number of digits
                raise GamepadMapError(f"{key} = {value}: number too large") from exc
            if isinstance(value, int) and int(top[key]) != value:  # beyond 2**53: rounded
                raise GamepadMapError(
                    f"{key} = {value}: integer too large to be represented exactly (it would "
                    f"be read as {top[key]!r}); use a smaller value"
                )
    return replace(base, **top, **sections)


def _as_index(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise GamepadMapError(f"{where} = {v!r}: index must be an integer")
    return v


def _as_sign(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or float(v) not in (1.0, -1.0):
        raise GamepadMapError(f"{where} = {v!r}: sign must be +1 or -1")
    return float(v)


def load_gamepad_map(path: str | Path, base: GamepadMap = DEFAULT_MAP) -> GamepadMap:
    """Load a gamepad map from a TOML file (``tomllib``), overriding ``base``.

    Raises:
        MissingFileError: no file at ``path``.
        GamepadMapError: the file is unreadable, not UTF-8, not TOML, or not a valid map; the
            message names the file and the problem.
    """
    p = Path(path)
    if not p.exists():
        raise MissingFileError(
            f"no gamepad map at {p}; copy {default_map_path()} and edit it, or omit the option"
        )
    try:
        with p.open("rb") as fh:
            cfg = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise GamepadMapError(f"{p}: invalid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise GamepadMapError(
            f"{p}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
            "save the map as UTF-8 TOML"
        ) from exc
    except RecursionError as exc:
        raise GamepadMapError(f"{p}: invalid TOML: arrays/tables nested too deeply") from exc
    except OSError as exc:
        raise GamepadMapError(f"{p}: cannot read the gamepad map ({exc.strerror or exc})") from exc
    try:
        return gamepad_map_from_dict(cfg, base)
    except GamepadMapError as exc:
        raise GamepadMapError(f"{p}: {exc}") from exc


def default_map_path() -> Path:
    """Path of the packaged ``default_map.toml`` (the documented defaults, a remap template)."""
    return Path(__file__).with_name("default_map.toml")


def radial_deadzone(x: float, y: float, deadzone: float) -> tuple[float, float]:
    """Radial deadzone with rescaling: 0 inside ``deadzone``, magnitude ramps to 1 at the rim.

    The output is clipped to the unit disc (square-gated sticks report up to sqrt(2)).
    """
    m = math.hypot(x, y)
    if m <= deadzone or m == 0.0:
        return 0.0, 0.0
    out = (min(m, 1.0) - deadzone) / (1.0 - deadzone)
    return x * out / m, y * out / m


def trigger_value(raw: float, gmap: GamepadMap) -> float:
    """Trigger travel in 0..1 from a raw reading, with a rescaled deadzone."""
    t = (raw - gmap.trigger_rest) / (gmap.trigger_full - gmap.trigger_rest)
    t = min(max(t, 0.0), 1.0)
    if t <= gmap.trigger_deadzone:
        return 0.0
    return (t - gmap.trigger_deadzone) / (1.0 - gmap.trigger_deadzone)


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def twist_from_axes(
    axes: Sequence[float], buttons: Sequence[int | bool], gmap: GamepadMap = DEFAULT_MAP
) -> tuple[np.ndarray, float | None, bool]:
    """Map one gamepad reading to ``(twist6, gripper_cmd, talk_held)`` (see module docstring).

    ``twist6`` is ``[vx, vy, vz, wx, wy, wz]`` in the base frame (m/s, rad/s). ``gripper_cmd`` is
    :data:`GRIPPER_CLOSE` while "A" is held, :data:`GRIPPER_OPEN` while "B" is held and ``None``
    otherwise (also when both are held: ambiguous, ignored). ``talk_held`` is "X".
    A reading with all sticks inside the deadzone and no trigger/bumper gives an exactly zero
    twist (the user is idle, ``I_user = 0`` in Algorithm 1).
    """
    a, b, s = gmap.axes, gmap.buttons, gmap.signs
    if len(axes) < gmap.min_axes:
        raise IndexError(f"map {gmap.name!r} needs {gmap.min_axes} axes, reading has {len(axes)}")
    if len(buttons) < gmap.min_buttons:
        raise IndexError(
            f"map {gmap.name!r} needs {gmap.min_buttons} buttons, reading has {len(buttons)}"
        )
    raw = [float(axes[i]) for i in range(len(axes))]
    if not all(math.isfinite(v) for v in raw):
        raise ValueError(f"non-finite axis reading: {raw}")
    # Stick directions in the operator frame: right, forward (= up on the stick) in -1..1.
    lr, lf = radial_deadzone(s.left_x * raw[a.left_x], s.left_y * raw[a.left_y], gmap.deadzone)
    rr, rf = radial_deadzone(s.right_x * raw[a.right_x], s.right_y * raw[a.right_y], gmap.deadzone)
    z = float(bool(buttons[b.lb])) - trigger_value(raw[a.left_trigger], gmap)
    yaw = float(bool(buttons[b.rb])) - trigger_value(raw[a.right_trigger], gmap)
    # Operator frame: x forward, y left, z up. Rotate about z into the base frame.
    c, sn = math.cos(math.radians(gmap.view_yaw_deg)), math.sin(math.radians(gmap.view_yaw_deg))
    rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    lin = rot @ np.array([lf, -lr, z])
    ang = rot @ np.array([rr, rf, yaw])
    twist = np.concatenate(
        [
            _clip_norm(gmap.max_linear_speed * lin, gmap.max_linear_speed),
            _clip_norm(gmap.max_angular_speed * ang, gmap.max_angular_speed),
        ]
    )
    twist[twist == 0.0] = 0.0  # no negative zeros
    grasp, release = bool(buttons[b.a]), bool(buttons[b.b])
    gripper = None if grasp == release else GRIPPER_CLOSE if grasp else GRIPPER_OPEN
    return twist, gripper, bool(buttons[b.x])


def safety_buttons(
    buttons: Sequence[int | bool], gmap: GamepadMap = DEFAULT_MAP
) -> tuple[bool, bool]:
    """``(e-stop pressed, reset pressed)`` from a reading (False where the device lacks them)."""
    b = gmap.buttons

    def down(i: int) -> bool:
        return i < len(buttons) and bool(buttons[i])

    return down(b.back), down(b.start)


def neutral_frame(gmap: GamepadMap = DEFAULT_MAP) -> tuple[list[float], list[int]]:
    """Raw ``(axes, buttons)`` of a gamepad at rest under ``gmap`` (triggers released)."""
    axes = [0.0] * gmap.min_axes
    axes[gmap.axes.left_trigger] = gmap.trigger_rest
    axes[gmap.axes.right_trigger] = gmap.trigger_rest
    return axes, [0] * gmap.min_buttons


def axes_from_controls(
    left: tuple[float, float] = (0.0, 0.0),
    right: tuple[float, float] = (0.0, 0.0),
    left_trigger: float = 0.0,
    right_trigger: float = 0.0,
    pressed: Sequence[str] = (),
    gmap: GamepadMap = DEFAULT_MAP,
) -> tuple[list[float], list[int]]:
    """Raw ``(axes, buttons)`` a pad would report for the given physical controls.

    ``left``/``right`` are ``(right, up)`` stick deflections in -1..1 (up positive),
    triggers are travel 0..1, ``pressed`` names buttons (``"a"``, ``"lb"``, ...). The inverse
    of the raw side of :func:`twist_from_axes`; used by the keyboard, scripted devices and
    simulated users so that they exercise the same deadzone/sign/trigger path as a real pad.
    """
    axes, buttons = neutral_frame(gmap)
    a, s = gmap.axes, gmap.signs
    axes[a.left_x], axes[a.left_y] = left[0] / s.left_x, left[1] / s.left_y
    axes[a.right_x], axes[a.right_y] = right[0] / s.right_x, right[1] / s.right_y
    span = gmap.trigger_full - gmap.trigger_rest
    axes[a.left_trigger] = gmap.trigger_rest + min(max(left_trigger, 0.0), 1.0) * span
    axes[a.right_trigger] = gmap.trigger_rest + min(max(right_trigger, 0.0), 1.0) * span
    for name in pressed:
        if name not in BUTTON_NAMES + SAFETY_BUTTONS:
            raise KeyError(f"unknown button {name!r}; known: {BUTTON_NAMES + SAFETY_BUTTONS}")
        index = getattr(gmap.buttons, name)
        buttons += [0] * (index + 1 - len(buttons))
        buttons[index] = 1
    return axes, buttons
