"""A person at a teleop device and a push-to-talk microphone, as the loop's ``UserInterface``.

:func:`make_device` builds the device a flag names (``gamepad``, ``keyboard``, ``terminal``,
``scripted``: a gamepad script file, :mod:`assistron.teleop.script`);
:class:`PersonInput` reads it every tick and, when a recorder and a voice pipeline are given,
turns a finished utterance into a prompt.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from assistron.core.interfaces import Mode, UserInput
from assistron.errors import ConfigError
from assistron.util.registry import Registry

DeviceFactory = Callable[[Any, "Path | None"], Any]
"""``factory(gamepad_map_or_None, script_or_None) -> device`` (a teleop device)."""

DEVICES: Registry[DeviceFactory] = Registry("device")
"""Every ``--device`` by name."""


class PersonInput:
    """A person at a teleop device (+ push-to-talk microphone): the loop's ``UserInterface``."""

    def __init__(self, device: Any, voice: Any = None, recorder: Any = None) -> None:
        self.device, self.voice, self.recorder = device, voice, recorder

    def read(
        self, observation: Mapping[str, Any], now: float, mode: Mode | None = None
    ) -> UserInput:
        from assistron.teleop.devices import DeviceDisconnected, read_command

        try:
            cmd = read_command(self.device)
        except DeviceDisconnected as exc:
            return UserInput(estop=True, message=f"{exc}: arm stopped (e-stop latched)")
        transcript, message = None, None
        if self.recorder is not None:
            try:
                audio = self.recorder.update(cmd.talk)
            except Exception as exc:  # stop the arm once; voice off, so reset can resume
                self.recorder = None
                return UserInput(
                    estop=True,
                    message=f"user input failed: {exc}; voice off: "
                    "press reset (START / C) to go on with the joystick",
                )
            if audio is not None:
                heard = self.voice.hear(audio)
                if heard.prompt is None:
                    message = heard.message
                else:
                    transcript = heard.prompt
                    message = f"heard: {heard.transcript.text!r} -> prompt {heard.prompt!r}"
        if cmd.estop:
            message = "e-stop pressed: arm held (press reset to resume)"
        return UserInput(
            cmd.twist, cmd.gripper, cmd.talk, transcript, cmd.estop, message, reset=cmd.reset
        )

    def close(self) -> None:
        """Release the device."""
        close = getattr(self.device, "close", None)
        if close is not None:
            close()


def make_device(name: str, gamepad_map: Path | None = None, script: Path | None = None) -> Any:
    """The teleop device called ``name`` (see :data:`DEVICES`), with an optional TOML remap;
    ``scripted`` replays ``script`` (none: a pad nobody touches)."""
    from assistron.teleop.mapping import load_gamepad_map

    factory = DEVICES.get(name)
    if script is not None and name != "scripted":
        raise ConfigError("--script is for --device scripted")
    return factory(load_gamepad_map(gamepad_map) if gamepad_map else None, script)


@DEVICES.register("gamepad", "an Xbox-layout gamepad")
def _gamepad(gmap: Any, script: Path | None) -> Any:
    from assistron.teleop import devices

    try:
        return devices.Gamepad(gmap=gmap)
    except devices.GamepadNotFound as exc:
        raise ConfigError(f"{exc} (or run with --device keyboard / terminal)") from exc


@DEVICES.register("keyboard", "keys in a pygame window")
def _keyboard(gmap: Any, script: Path | None) -> Any:
    from assistron.teleop import devices
    from assistron.teleop.mapping import DEFAULT_MAP

    return devices.KeyboardTeleop(gmap=gmap or DEFAULT_MAP, backend="pygame")


@DEVICES.register("terminal", "keys in this terminal")
def _terminal(gmap: Any, script: Path | None) -> Any:
    from assistron.teleop import devices
    from assistron.teleop.mapping import DEFAULT_MAP

    return devices.KeyboardTeleop(gmap=gmap or DEFAULT_MAP, backend="terminal")


@DEVICES.register("scripted", "a gamepad script, --script FILE; none: nobody touches the pad")
def _scripted(gmap: Any, script: Path | None) -> Any:
    from assistron.teleop import devices
    from assistron.teleop.mapping import DEFAULT_MAP
    from assistron.teleop.script import load_script

    if script is None:
        return devices.ScriptedTeleop([], gmap=gmap or DEFAULT_MAP)
    return load_script(script, gmap or DEFAULT_MAP)
