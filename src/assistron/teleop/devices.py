"""Input devices: an Xbox gamepad over ``pygame.joystick``, a keyboard fallback, a scripted pad.

Every device reads one raw :class:`TeleopFrame` per control step in the *gamepad's* layout
(axes and buttons under ``device.gamepad_map``), so the keyboard and scripted devices go through
exactly the same deadzone / sign / trigger / speed path (:func:`~.mapping.twist_from_axes`) as
a real pad. :func:`read_command` turns a frame into a :class:`TeleopCommand`.

A device that goes away mid-run (pygame ``JOYDEVICEREMOVED``, a failing read, a closed keyboard
window, EOF on the terminal) raises :class:`DeviceDisconnected`: the control loop must stop the
arm (zero joint velocity), say so with ``str(exc)``, and not fall back to the VLA silently.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Literal, Protocol

import numpy as np

from assistron.teleop.mapping import (
    DEFAULT_MAP,
    GamepadMap,
    GamepadMapError,
    axes_from_controls,
    neutral_frame,
    safety_buttons,
    twist_from_axes,
)


class DeviceDisconnected(RuntimeError):
    """The input device is gone. Stop the arm (zero velocity) and report ``str(exc)``."""


class GamepadNotFound(RuntimeError):
    """No joystick is visible to SDL when opening a :class:`Gamepad`."""


class UnknownGamepadWarning(UserWarning):
    """The gamepad's name does not look like an Xbox pad; the default Xbox map is used."""


@dataclass(frozen=True)
class TeleopFrame:
    """One raw reading: axis values (-1..1) and button states (0/1), SDL joystick order."""

    axes: tuple[float, ...]
    buttons: tuple[int, ...]

    @classmethod
    def of(cls, axes: Sequence[float], buttons: Sequence[int | bool]) -> TeleopFrame:
        """Frame from any sequences (coerced to float / int)."""
        return cls(tuple(float(a) for a in axes), tuple(int(bool(b)) for b in buttons))


@dataclass(frozen=True)
class TeleopCommand:
    """A mapped reading: base-frame twist (m/s, rad/s), gripper command or None, talk held."""

    twist: np.ndarray
    gripper: float | None
    talk: bool
    estop: bool = False
    reset: bool = False

    @property
    def idle(self) -> bool:
        """``I_user = 0``: no motion command (the gripper buttons do not count as motion)."""
        return not bool(np.any(self.twist != 0))


class TeleopDevice(Protocol):
    """What the control loop needs from an input device."""

    gamepad_map: GamepadMap

    def read(self) -> TeleopFrame:
        """Latest reading; raises :class:`DeviceDisconnected` if the device is gone."""
        ...

    def close(self) -> None:
        """Release the device (idempotent)."""
        ...


def read_command(device: TeleopDevice) -> TeleopCommand:
    """Read one frame from ``device`` and map it with the device's gamepad map."""
    frame = device.read()
    twist, gripper, talk = twist_from_axes(frame.axes, frame.buttons, device.gamepad_map)
    estop, reset = safety_buttons(frame.buttons, device.gamepad_map)
    return TeleopCommand(twist, gripper, talk, estop, reset)


# --------------------------------------------------------------------------- pygame / SDL


def init_pygame(headless: bool = True) -> ModuleType:
    """Import pygame and initialise only the display (event queue) and joystick subsystems.

    ``headless``: default ``SDL_VIDEODRIVER``/``SDL_AUDIODRIVER`` to ``dummy`` (no window
    needed to read a gamepad). Joystick events are allowed while no window has focus
    (``SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS=1``): the operator is usually looking at a viewer.
    Environment variables already set by the user win, except the one that would let a window
    probe GL and break the offscreen cameras (:func:`assistron.util.gl.before_sdl_window`).
    """
    from assistron.util.gl import before_sdl_window

    before_sdl_window()  # a window's GL probe would break offscreen EGL rendering (gl.py)
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    if headless:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import pygame

    if not pygame.display.get_init():
        pygame.display.init()
    if not pygame.joystick.get_init():
        pygame.joystick.init()
    return pygame


def looks_like_xbox(name: str) -> bool:
    """Whether an SDL joystick name is an Xbox (or XInput) pad the default map fits."""
    n = name.lower()
    return any(k in n for k in ("xbox", "x-box", "xinput", "x360"))


_REMOVED_INSTANCES: set[int] = set()
"""Instance ids seen in JOYDEVICEREMOVED events (shared: several pads may drain the queue)."""

_JOY_MOTION_EVENTS = (
    "JOYAXISMOTION",
    "JOYBALLMOTION",
    "JOYHATMOTION",
    "JOYBUTTONDOWN",
    "JOYBUTTONUP",
)


class Gamepad:
    """Adapter over ``pygame.joystick``: one :class:`TeleopFrame` per :meth:`read`.

    Picks the joystick whose name contains ``name`` (case-insensitive), else the one at
    ``index``, else the first. Without ``gmap``, a pad whose name does not look like an Xbox pad
    gets the default Xbox map and an :class:`UnknownGamepadWarning` saying how to remap.
    Trigger guard: some drivers report an untouched trigger as 0.0 (half pressed) until it first
    moves; a trigger axis reads as released until it has reported a value other than exactly 0.
    """

    def __init__(
        self,
        gmap: GamepadMap | None = None,
        index: int | None = None,
        name: str | None = None,
        headless: bool = True,
    ) -> None:
        pg = self._pg = init_pygame(headless)
        count = pg.joystick.get_count()
        if count == 0:
            raise GamepadNotFound(
                "no gamepad found (pygame/SDL sees 0 joysticks): plug one in, check permissions "
                "on /dev/input/event*, or use KeyboardTeleop"
            )
        names = [pg.joystick.Joystick(i).get_name() for i in range(count)]
        if name is not None:
            hits = [i for i, n in enumerate(names) if name.lower() in n.lower()]
            if not hits:
                raise GamepadNotFound(f"no gamepad named like {name!r}; connected: {names}")
            idx = hits[0]
        else:
            idx = 0 if index is None else index
            if not 0 <= idx < count:
                raise GamepadNotFound(f"gamepad index {idx} out of range; connected: {names}")
        self._joy = pg.joystick.Joystick(idx)
        self._joy.init()
        self.name: str = self._joy.get_name()
        self.instance_id: int = self._joy.get_instance_id()
        _REMOVED_INSTANCES.discard(self.instance_id)
        if gmap is None:
            if not looks_like_xbox(self.name):
                warnings.warn(
                    f"gamepad {self.name!r} is not a known Xbox pad: using the default Xbox 360 "
                    "map (SDL2 joystick indices). If sticks/buttons are wrong, copy "
                    "assistron/teleop/default_map.toml, edit the indices and pass "
                    "Gamepad(gmap=load_gamepad_map(path)).",
                    UnknownGamepadWarning,
                    stacklevel=2,
                )
            gmap = DEFAULT_MAP
        self.gamepad_map: GamepadMap = gmap
        self.num_axes = self._joy.get_numaxes()
        self.num_buttons = self._joy.get_numbuttons()
        if self.num_axes < gmap.min_axes or self.num_buttons < gmap.min_buttons:
            raise GamepadMapError(
                f"gamepad {self.name!r} has {self.num_axes} axes / {self.num_buttons} buttons, "
                f"map {gmap.name!r} needs {gmap.min_axes} / {gmap.min_buttons}"
            )
        self._triggers = (gmap.axes.left_trigger, gmap.axes.right_trigger)
        self._armed = {a: False for a in self._triggers}
        self._motion_types = [getattr(pg, e) for e in _JOY_MOTION_EVENTS]
        self._closed = False

    def read(self) -> TeleopFrame:
        """Latest axes/buttons; raises :class:`DeviceDisconnected` once the pad is removed."""
        pg = self._pg
        if self._closed:
            raise DeviceDisconnected(f"gamepad {self.name!r} was closed")
        try:
            for ev in pg.event.get(eventtype=pg.JOYDEVICEREMOVED):
                _REMOVED_INSTANCES.add(int(ev.instance_id))
            # The state is read by polling; drop per-motion events so the queue never fills.
            pg.event.clear(eventtype=self._motion_types)
        except pg.error as exc:
            raise DeviceDisconnected(f"gamepad {self.name!r}: event queue failed: {exc}") from exc
        if self.instance_id in _REMOVED_INSTANCES:
            raise DeviceDisconnected(
                f"gamepad {self.name!r} (instance {self.instance_id}) was disconnected"
            )
        try:
            axes = [float(self._joy.get_axis(i)) for i in range(self.num_axes)]
            buttons = [int(self._joy.get_button(i)) for i in range(self.num_buttons)]
        except pg.error as exc:
            raise DeviceDisconnected(f"gamepad {self.name!r}: read failed: {exc}") from exc
        rest = self.gamepad_map.trigger_rest
        for a in self._triggers:
            if not self._armed[a]:
                if axes[a] != 0.0:
                    self._armed[a] = True
                else:
                    axes[a] = rest
        return TeleopFrame(tuple(axes), tuple(buttons))

    def rumble(self, intensity: float = 0.4, duration_s: float = 0.2) -> bool:
        """Buzz both motors at ``intensity`` (0..1) for ``duration_s``, without blocking (SDL
        stops it); the authors' system does this when control passes to the person (0.4 for
        0.2 s). False when the pad has no rumble motors or is gone."""
        if self._closed:
            return False
        level = min(max(float(intensity), 0.0), 1.0)
        try:
            return bool(self._joy.rumble(level, level, max(1, round(1e3 * duration_s))))
        except self._pg.error:
            return False

    def close(self) -> None:
        """Release the joystick (the pygame subsystems stay initialised)."""
        if not self._closed:
            self._closed = True
            try:
                self._joy.quit()
            except self._pg.error:
                pass


# --------------------------------------------------------------------------- keyboard

KEY_BINDINGS: dict[str, str] = {
    "w": "left up: +x (forward)",
    "s": "left down: -x",
    "a": "left left: +y (robot's left)",
    "d": "left right: -y",
    "e": "LB: +z (up)",
    "q": "LT: -z (down)",
    "i": "right up: +pitch (wy)",
    "k": "right down: -pitch",
    "l": "right right: +roll (wx)",
    "j": "right left: -roll",
    "u": "RB: +yaw (wz, counter-clockwise from above)",
    "o": "RT: -yaw",
    "g": "A: grasp",
    "r": "B: release",
    "space": "X: talk (pygame: hold; terminal: press to toggle)",
    "p": "BACK: e-stop (latches; the arm holds still)",
    "c": "START: reset (clears a latched e-stop)",
}
"""Keyboard layout: each key acts like full deflection of the named gamepad control."""


def frame_from_keys(
    pressed: Iterable[str], gmap: GamepadMap = DEFAULT_MAP, gain: float = 1.0
) -> TeleopFrame:
    """Gamepad frame equivalent to the held keys (names as :data:`KEY_BINDINGS`).

    ``gain`` (0..1] is the stick deflection/trigger travel a key produces (1: full speed).
    """
    keys = {k.lower() for k in pressed}
    g = float(gain)

    def axis(pos: str, neg: str) -> float:
        return g * ((pos in keys) - (neg in keys))

    keymap = (
        ("e", "lb"),
        ("u", "rb"),
        ("g", "a"),
        ("r", "b"),
        ("space", "x"),
        ("p", "back"),
        ("c", "start"),
    )
    buttons = [b for k, b in keymap if k in keys]
    axes, btns = axes_from_controls(
        left=(axis("d", "a"), axis("w", "s")),
        right=(axis("l", "j"), axis("i", "k")),
        left_trigger=g * ("q" in keys),
        right_trigger=g * ("o" in keys),
        pressed=buttons,
        gmap=gmap,
    )
    return TeleopFrame.of(axes, btns)


class KeyboardTeleop:
    """Keyboard fallback with the same semantics as the gamepad (see :data:`KEY_BINDINGS`).

    ``backend="pygame"``: opens a small pygame window and tracks KEYDOWN/KEYUP events (true
    key-hold; the window must have focus; losing focus releases every key, closing the window
    raises :class:`DeviceDisconnected`). ``backend="terminal"``: puts ``fd`` (stdin) in cbreak
    mode with ``termios``/``tty`` and polls it with ``select`` (non-blocking, no curses).
    Terminals send no key-up events, so a key counts as held for ``hold_s`` after its last
    (auto-repeated) character -- long enough to bridge the usual ~0.5 s auto-repeat delay,
    which is also the release latency -- and space *toggles* talk. Esc releases everything.
    EOF on the terminal raises :class:`DeviceDisconnected`.
    """

    def __init__(
        self,
        gmap: GamepadMap = DEFAULT_MAP,
        backend: Literal["pygame", "terminal"] = "pygame",
        gain: float = 0.5,
        hold_s: float = 0.6,
        fd: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        headless: bool = False,
    ) -> None:
        if not 0.0 < gain <= 1.0:
            raise ValueError("gain must be in (0, 1]")
        self.gamepad_map = gmap
        self.backend = backend
        self.gain = gain
        self.hold_s = hold_s
        self._clock = clock
        self._closed = False
        self._held: set[str] = set()
        self._last_seen: dict[str, float] = {}
        self._talk_toggled = False
        if backend == "pygame":
            # the window's X class (read when SDL's video starts), for task bars and tools
            os.environ.setdefault("SDL_VIDEO_X11_WMCLASS", "assistron-keyboard")
            pg = self._pg = init_pygame(headless=headless)
            from assistron.util.gl import before_gl_context

            before_gl_context()  # a window may load Mesa: triton first (see gl.py)
            self._screen = pg.display.set_mode((360, 80))
            pg.display.set_caption("Assistron keyboard teleop (keep focus here)")
        elif backend == "terminal":
            self._fd = sys.stdin.fileno() if fd is None else fd
            if not os.isatty(self._fd):
                raise RuntimeError("terminal keyboard teleop needs a TTY on stdin")
            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)
        else:
            raise ValueError(f"backend must be 'pygame' or 'terminal', got {backend!r}")

    def pressed(self) -> set[str]:
        """Keys currently considered held (after :meth:`read` processed the input)."""
        if self.backend == "pygame":
            return set(self._held)
        now = self._clock()
        keys = {k for k, t in self._last_seen.items() if now - t <= self.hold_s}
        if self._talk_toggled:
            keys.add("space")
        return keys

    def read(self) -> TeleopFrame:
        """Process pending key input and return the equivalent gamepad frame."""
        if self._closed:
            raise DeviceDisconnected("keyboard teleop was closed")
        if self.backend == "pygame":
            self._poll_pygame()
        else:
            self._poll_terminal()
        return frame_from_keys(self.pressed(), self.gamepad_map, self.gain)

    def _poll_pygame(self) -> None:
        pg = self._pg
        for ev in pg.event.get((pg.KEYDOWN, pg.KEYUP, pg.QUIT, pg.WINDOWFOCUSLOST)):
            if ev.type == pg.QUIT:
                self._held.clear()
                raise DeviceDisconnected("keyboard teleop window was closed")
            if ev.type == pg.WINDOWFOCUSLOST:
                self._held.clear()
                continue
            key = pg.key.name(ev.key).lower()
            if key not in KEY_BINDINGS:
                continue
            if ev.type == pg.KEYDOWN:
                self._held.add(key)
            else:
                self._held.discard(key)

    def _poll_terminal(self) -> None:
        while select.select([self._fd], [], [], 0.0)[0]:
            try:
                data = os.read(self._fd, 64)
            except OSError as exc:
                raise DeviceDisconnected(f"terminal read failed: {exc}") from exc
            if not data:
                self._last_seen.clear()
                raise DeviceDisconnected("terminal closed (EOF on stdin)")
            now = self._clock()
            for ch in data.decode(errors="ignore").lower():
                if ch == "\x1b":
                    self._last_seen.clear()
                    self._talk_toggled = False
                elif ch == " ":
                    self._talk_toggled = not self._talk_toggled
                elif ch in KEY_BINDINGS:
                    self._last_seen[ch] = now

    def close(self) -> None:
        """Restore the terminal / close the window (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.backend == "terminal":
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        else:
            self._pg.display.quit()


# --------------------------------------------------------------------------- scripted

OnEnd = Literal["idle", "hold", "loop", "disconnect"]


class ScriptedTeleop:
    """Replays a list of raw frames (tests, simulated users), one per :meth:`read`.

    ``on_end`` says what happens after the last frame: ``"idle"`` (neutral pad), ``"hold"``
    (repeat the last frame), ``"loop"`` or ``"disconnect"`` (raise :class:`DeviceDisconnected`).
    ``disconnect_after=n`` simulates the pad being unplugged after ``n`` reads.
    """

    def __init__(
        self,
        frames: Iterable[TeleopFrame | tuple[Sequence[float], Sequence[int | bool]]],
        gmap: GamepadMap = DEFAULT_MAP,
        on_end: OnEnd = "idle",
        disconnect_after: int | None = None,
    ) -> None:
        self.gamepad_map = gmap
        self.frames = [f if isinstance(f, TeleopFrame) else TeleopFrame.of(*f) for f in frames]
        if on_end not in ("idle", "hold", "loop", "disconnect"):
            raise ValueError(f"unknown on_end {on_end!r}")
        if on_end in ("hold", "loop") and not self.frames:
            raise ValueError(f"on_end={on_end!r} needs at least one frame")
        self.on_end: OnEnd = on_end
        self.disconnect_after = disconnect_after
        self.reads = 0
        self._closed = False

    def read(self) -> TeleopFrame:
        """Next scripted frame."""
        if self._closed:
            raise DeviceDisconnected("scripted teleop was closed")
        if self.disconnect_after is not None and self.reads >= self.disconnect_after:
            raise DeviceDisconnected(f"scripted gamepad disconnected after {self.reads} reads")
        i = self.reads
        self.reads += 1
        if i < len(self.frames):
            return self.frames[i]
        if self.on_end == "hold":
            return self.frames[-1]
        if self.on_end == "loop":
            return self.frames[i % len(self.frames)]
        if self.on_end == "disconnect":
            raise DeviceDisconnected(f"scripted gamepad ran out of frames after {i}")
        return TeleopFrame.of(*neutral_frame(self.gamepad_map))

    def close(self) -> None:
        """Stop replaying; later reads raise :class:`DeviceDisconnected`."""
        self._closed = True


def monitor(device: TeleopDevice, hz: float = 15.0, steps: int | None = None) -> None:
    """Print raw axes/buttons and the mapped command at ``hz`` (find your pad's indices)."""
    i = 0
    try:
        while steps is None or i < steps:
            frame = device.read()
            twist, grip, talk = twist_from_axes(frame.axes, frame.buttons, device.gamepad_map)
            axes = " ".join(f"{a:+.2f}" for a in frame.axes)
            btns = "".join(str(b) for b in frame.buttons)
            tw = " ".join(f"{t:+.3f}" for t in twist)
            print(f"axes [{axes}] buttons {btns} -> twist [{tw}] grip {grip} talk {talk}")
            time.sleep(1.0 / hz)
            i += 1
    except DeviceDisconnected as exc:
        print(f"STOP: {exc}")
    finally:
        device.close()


if __name__ == "__main__":  # pragma: no cover - manual tool
    # python -m assistron.teleop.devices [keyboard|terminal]
    arg = sys.argv[1] if len(sys.argv) > 1 else "gamepad"
    if arg == "keyboard":
        monitor(KeyboardTeleop(backend="pygame"))
    elif arg == "terminal":
        monitor(KeyboardTeleop(backend="terminal"))
    else:
        monitor(Gamepad())
