"""Devices: scripted pad, keyboard (pygame events and a real pty), and the pygame gamepad.

The gamepad tests drive a real SDL2 *virtual joystick* (``tests/virtual_pad.py``: the SDL2
library that pygame loaded, via ctypes): pygame sees it exactly like a plugged-in pad,
detaching it produces a genuine ``JOYDEVICEREMOVED`` event mid-run, and a rumble request goes
through SDL's own virtual-joystick callback.
"""

from __future__ import annotations

import os
import pty
from collections.abc import Iterator

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

from assistron.teleop.devices import (
    DeviceDisconnected,
    Gamepad,
    GamepadNotFound,
    KeyboardTeleop,
    ScriptedTeleop,
    TeleopFrame,
    UnknownGamepadWarning,
    frame_from_keys,
    init_pygame,
    looks_like_xbox,
    read_command,
)
from assistron.teleop.mapping import (
    DEFAULT_MAP,
    GRIPPER_CLOSE,
    GamepadMap,
    GamepadMapError,
    axes_from_controls,
    neutral_frame,
)
from virtual_pad import VirtualPad

V, W = DEFAULT_MAP.max_linear_speed, DEFAULT_MAP.max_angular_speed


# --------------------------------------------------------------------------- scripted


def test_scripted_replays_and_maps() -> None:
    frames = [
        axes_from_controls(left=(0.0, 1.0)),
        axes_from_controls(pressed=["a"]),
        axes_from_controls(right_trigger=1.0, pressed=["x"]),
    ]
    dev = ScriptedTeleop(frames)
    c = read_command(dev)
    np.testing.assert_allclose(c.twist, [V, 0, 0, 0, 0, 0], atol=1e-12)
    assert not c.idle
    c = read_command(dev)
    assert c.idle and c.gripper == GRIPPER_CLOSE
    c = read_command(dev)
    np.testing.assert_allclose(c.twist, [0, 0, 0, 0, 0, -W], atol=1e-12)
    assert c.talk
    # After the script: neutral pad.
    c = read_command(dev)
    assert c.idle and c.gripper is None and not c.talk
    assert dev.reads == 4


def test_scripted_on_end_modes() -> None:
    f = axes_from_controls(left=(1.0, 0.0))
    hold = ScriptedTeleop([f], on_end="hold")
    assert [hold.read() for _ in range(3)] == [TeleopFrame.of(*f)] * 3
    loop = ScriptedTeleop([f, neutral_frame()], on_end="loop")
    assert [loop.read() for _ in range(4)][2] == TeleopFrame.of(*f)
    end = ScriptedTeleop([f], on_end="disconnect")
    end.read()
    with pytest.raises(DeviceDisconnected, match="ran out"):
        end.read()
    with pytest.raises(ValueError):
        ScriptedTeleop([], on_end="hold")


def test_scripted_disconnect_mid_run_stops_the_loop() -> None:
    """A control loop sees the pad vanish, zeroes the arm and reports why."""
    dev = ScriptedTeleop([axes_from_controls(left=(0.0, 1.0))], on_end="hold", disconnect_after=3)
    commanded: list[np.ndarray] = []
    message = ""
    for _ in range(10):
        try:
            commanded.append(read_command(dev).twist)
        except DeviceDisconnected as exc:
            commanded.append(np.zeros(6))  # stop the arm
            message = str(exc)
            break
    assert len(commanded) == 4 and not np.any(commanded[-1]) and np.all(commanded[0][0] > 0)
    assert "disconnected after 3 reads" in message
    dev.close()
    with pytest.raises(DeviceDisconnected, match="closed"):
        dev.read()


# --------------------------------------------------------------------------- keyboard


def test_frame_from_keys_matches_gamepad_semantics() -> None:
    c = read_command(ScriptedTeleop([frame_from_keys({"w", "e"})]))
    np.testing.assert_allclose(c.twist, [V, 0, V, 0, 0, 0] / np.sqrt(2), atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"a"})]))
    np.testing.assert_allclose(c.twist, [0, V, 0, 0, 0, 0], atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"q"})]))
    np.testing.assert_allclose(c.twist, [0, 0, -V, 0, 0, 0], atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"l"})]))
    np.testing.assert_allclose(c.twist, [0, 0, 0, W, 0, 0], atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"i"})]))
    np.testing.assert_allclose(c.twist, [0, 0, 0, 0, W, 0], atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"u"})]))
    np.testing.assert_allclose(c.twist, [0, 0, 0, 0, 0, W], atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"o"})]))
    np.testing.assert_allclose(c.twist, [0, 0, 0, 0, 0, -W], atol=1e-12)
    c = read_command(ScriptedTeleop([frame_from_keys({"w", "s", "g", "space"})]))
    assert c.idle and c.gripper == GRIPPER_CLOSE and c.talk  # opposite keys cancel
    # gain: half deflection, through the same rescaled deadzone as a stick.
    c = read_command(ScriptedTeleop([frame_from_keys({"w"}, gain=0.5)]))
    dz = DEFAULT_MAP.deadzone
    assert c.twist[0] == pytest.approx(V * (0.5 - dz) / (1 - dz))


def test_keyboard_pygame_backend_from_events() -> None:
    pg = init_pygame()
    kb = KeyboardTeleop(backend="pygame", gain=1.0)
    try:
        pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_w, mod=0, unicode="w", scancode=0))
        pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_SPACE, mod=0, unicode=" ", scancode=0))
        c = read_command(kb)
        np.testing.assert_allclose(c.twist, [V, 0, 0, 0, 0, 0], atol=1e-12)
        assert c.talk and kb.pressed() == {"w", "space"}
        c = read_command(kb)  # still held: no key-up yet
        assert c.twist[0] == pytest.approx(V)
        pg.event.post(pg.event.Event(pg.KEYUP, key=pg.K_w, mod=0, unicode="w", scancode=0))
        c = read_command(kb)
        assert c.idle and c.talk
        pg.event.post(pg.event.Event(pg.WINDOWFOCUSLOST))
        assert kb.pressed() == {"space"} and not read_command(kb).talk
        pg.event.post(pg.event.Event(pg.QUIT))
        with pytest.raises(DeviceDisconnected, match="window was closed"):
            kb.read()
    finally:
        kb.close()


def test_keyboard_terminal_backend_on_a_pty() -> None:
    master, slave = pty.openpty()
    now = [0.0]
    kb = KeyboardTeleop(backend="terminal", fd=slave, hold_s=0.5, clock=lambda: now[0], gain=1.0)
    try:
        assert read_command(kb).idle  # nothing typed, non-blocking
        os.write(master, b"d")
        c = read_command(kb)
        np.testing.assert_allclose(c.twist, [0, -V, 0, 0, 0, 0], atol=1e-12)
        now[0] = 0.4  # within hold_s of the last character: still held
        assert read_command(kb).twist[1] == pytest.approx(-V)
        now[0] = 0.6  # no auto-repeat arrived: released
        assert read_command(kb).idle
        os.write(master, b"R ")  # release (upper case works) + toggle talk
        c = read_command(kb)
        assert c.gripper == 0.0 and c.talk
        now[0] = 2.0
        c = read_command(kb)
        assert c.gripper is None and c.talk  # talk is a toggle in terminal mode
        os.write(master, b"w\x1b")  # Esc releases everything
        assert not read_command(kb).talk and read_command(kb).idle
    finally:
        kb.close()
        os.close(master)
        os.close(slave)


def test_keyboard_terminal_needs_tty(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with open(tmp_path / "f", "w") as fh, pytest.raises(RuntimeError, match="TTY"):
        KeyboardTeleop(backend="terminal", fd=fh.fileno())


# --------------------------------------------------------------------------- gamepad


def test_looks_like_xbox() -> None:
    for n in (
        "Xbox 360 Controller",
        "Xbox One S Controller",
        "Microsoft X-Box 360 pad",
        "XInput Controller #1",
        "Xbox Series X Controller",
    ):
        assert looks_like_xbox(n)
    for n in ("PS4 Controller", "Virtual Controller", "Logitech Dual Action"):
        assert not looks_like_xbox(n)


def test_no_gamepad_connected() -> None:
    pg = init_pygame()
    if pg.joystick.get_count() > 0:
        pytest.skip("a real joystick is connected")
    with pytest.raises(GamepadNotFound, match="0 joysticks"):
        Gamepad()


@pytest.fixture
def virtual_pad() -> Iterator[VirtualPad]:
    pg = init_pygame()
    if pg.joystick.get_count() > 0:
        pytest.skip("a real joystick is connected")
    pad = VirtualPad()
    pg.event.pump()
    yield pad
    pad.detach()
    pg.event.pump()


def test_gamepad_reads_virtual_pad_and_detects_unplugging(virtual_pad: VirtualPad) -> None:
    with pytest.warns(UnknownGamepadWarning, match="default_map.toml"):
        pad = Gamepad()  # SDL names it "Virtual Controller": not an Xbox name
    try:
        assert pad.gamepad_map == DEFAULT_MAP and pad.num_axes == 6
        assert read_command(pad).idle
        axes, buttons = axes_from_controls(left=(0.0, 1.0), pressed=["a", "lb"])
        virtual_pad.set(axes, buttons + [0] * 5)
        c = read_command(pad)
        np.testing.assert_allclose(c.twist, [V, 0, V, 0, 0, 0] / np.sqrt(2), atol=1e-3)
        assert c.gripper == GRIPPER_CLOSE and not c.talk
        # Unplugged mid-run: a genuine JOYDEVICEREMOVED event.
        virtual_pad.detach()
        with pytest.raises(DeviceDisconnected, match="was disconnected"):
            pad.read()
        with pytest.raises(DeviceDisconnected):
            pad.read()  # and it stays disconnected
    finally:
        pad.close()


def test_gamepad_trigger_guard(virtual_pad: VirtualPad) -> None:
    """An untouched trigger that reports 0.0 (half pressed) reads as released until it moves."""
    virtual_pad.set(axes=[0.0] * 6)
    pad = Gamepad(gmap=DEFAULT_MAP)  # explicit map: no warning
    try:
        assert read_command(pad).idle
        virtual_pad.set(axes=[0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        assert read_command(pad).twist[2] == pytest.approx(-V, rel=1e-3)  # armed by moving
        virtual_pad.set(axes=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        assert read_command(pad).twist[2] < -0.05  # now 0.0 really is half pressed
    finally:
        pad.close()


def test_gamepad_selection_and_capability_checks(virtual_pad: VirtualPad) -> None:
    with pytest.raises(GamepadNotFound, match="no gamepad named like"):
        Gamepad(name="Xbox")
    with pytest.raises(GamepadNotFound, match="out of range"):
        Gamepad(index=3)
    big = GamepadMap(buttons=DEFAULT_MAP.buttons.__class__(lb=20))
    with pytest.raises(GamepadMapError, match="needs 6 / 21"):
        Gamepad(gmap=big, name="virtual")
    pad = Gamepad(gmap=DEFAULT_MAP, name="virtual")
    pad.close()
    with pytest.raises(DeviceDisconnected, match="closed"):
        pad.read()


def test_monitor_prints_and_reports_disconnect(capsys) -> None:  # type: ignore[no-untyped-def]
    from assistron.teleop.devices import monitor

    dev = ScriptedTeleop([axes_from_controls(pressed=["lb"])], disconnect_after=2, on_end="hold")
    monitor(dev, hz=1000.0)
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 3 and "+0.150" in out[0] and out[-1].startswith("STOP: ")


def test_gamepad_rumble_reaches_the_pad_through_sdl(virtual_pad: VirtualPad) -> None:
    """``Gamepad.rumble`` is pygame's ``Joystick.rumble``: SDL calls the pad's motors (here the
    virtual pad's rumble callback) with both motors at the intensity, 0.4 by default."""
    pad = Gamepad(gmap=DEFAULT_MAP, name="virtual")
    try:
        assert pad.rumble()
        _, low, high = virtual_pad.rumbles[-1]
        assert low == high == round(0.4 * 0xFFFF)
        assert pad.rumble(intensity=3.0) and virtual_pad.rumbles[-1][1] == 0xFFFF  # clipped
    finally:
        pad.close()
    assert not pad.rumble()  # a closed pad does not buzz (and does not raise)
