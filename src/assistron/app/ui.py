"""What the person sees in ``assistron run``: the device's key map, and a one-line live status.

:func:`key_map` lists what each control does on the configured device (gamepad, keyboard,
terminal). :func:`status` turns a tick into one line: mode, ``p_it`` against its threshold,
the prompt in force, what the system waits for (the person's grasp or release after a
handover, a transcript, a reset after an e-stop) and the last safety event.
:class:`StatusLine` redraws it in place on a terminal (``\\r``), or logs it on change
elsewhere (a change of ``p_it`` alone at most twice a second); the MuJoCo viewer shows the
same text as an overlay and Rerun logs it. :func:`handover_to_person` says when a gamepad
rumbles. :class:`Display` is all of it, once a tick.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Mapping
from typing import Any, TextIO

from assistron.core.interfaces import Mode

_log = logging.getLogger("assistron.app.run")


def key_map(device: Any) -> str:
    """The controls of ``device`` (a Gamepad, KeyboardTeleop or anything with a gamepad map)."""
    from assistron.teleop.devices import KEY_BINDINGS, KeyboardTeleop

    if isinstance(device, KeyboardTeleop):
        rows = [f"  {key:>5}  {what}" for key, what in KEY_BINDINGS.items()]
        head = f"{device.backend} keys (hold a key = full stick deflection x {device.gain}):"
        return "\n".join([head, *rows])
    g = getattr(device, "gamepad_map", None)
    name = getattr(g, "name", "gamepad")
    return "\n".join(
        [
            f"{name}:",
            "  left stick       move the hand forward/back (+-x) and left/right (+-y)",
            "  LB / LT          up (+z) / down (-z)",
            "  right stick      roll / pitch the hand",
            "  RB / RT          yaw counter-clockwise / clockwise (seen from above)",
            "  A / B            grasp / release",
            "  X (hold)         talk: say the instruction, release to send it",
            "  BACK             e-stop (latches: the arm holds still)",
            "  START            reset (clears a latched e-stop)",
            f"  speeds           {getattr(g, 'max_linear_speed', 0):.2f} m/s, "
            f"{getattr(g, 'max_angular_speed', 0):.2f} rad/s at full deflection",
        ]
    )


def waiting_for(mode: Mode, loop: Any) -> str:
    """What the system waits for from the person, or ''."""
    if mode is Mode.STOP:
        return "e-stop latched: press reset (START / C)"
    if mode is Mode.VOICE:
        return "listening / waiting for the transcript"
    if mode is Mode.ASSIST and not (loop.records and loop.records[-1].i_user):
        arbiter = loop.arbiter
        closed = loop._gripper_cmd >= 0.5
        if arbiter.cached_grip >= 0.5 and not closed:
            return "your turn: line up and grasp (A)"
        if arbiter.cached_grip < 0.5 and closed:
            return "your turn: release (B)"
        return "your turn: move the stick"
    return ""


def status(rec: Any, loop: Any) -> str:
    """One line for this tick (see the module docstring)."""
    tau = loop.config.arbitration.tau_it
    p_it = "p_it  -  " if rec.p_it is None else f"p_it {rec.p_it:.2f}"
    parts = [
        f"{rec.t:6.1f}s",
        f"{rec.mode.value.upper():6s}",
        f"{p_it} (tau {tau:g})",
        f"prompt {rec.prompt!r}",
    ]
    wait = waiting_for(rec.mode, loop)
    if wait:
        parts.append(wait)
    safety = [e for e in rec.events if e.startswith(("safety:", "e-stop"))]
    if safety:
        parts.append(safety[-1][:60])
    return " | ".join(parts)


def handover_to_person(previous: Mode | None, rec: Any) -> bool:
    """Whether this tick is the detector handing control to the person (AUTO -> ASSIST with
    ``I_ia`` and the person idle): when a gamepad that can rumble does (as the authors' system
    does). A person who takes over with the stick already has the arm; no buzz then."""
    return previous is Mode.AUTO and rec.mode is Mode.ASSIST and rec.i_ia and not rec.i_user


def status_key(line: str) -> str:
    """The part of a :func:`status` line a person must see at once when it changes: everything
    but the clock and the ``p_it`` value (mode, prompt, what the system waits for, safety)."""
    parts = line.split(" | ")[1:]
    return " | ".join("p_it" if p.startswith("p_it") else p for p in parts)


class StatusLine:
    """Redraws the status in place on a terminal; logs it elsewhere. A change of mode, prompt,
    wait or safety message shows at once; a change of the clock or ``p_it`` alone at most once
    per ``interval_s`` of episode time (``p_it`` moves every tick in ASSIST)."""

    def __init__(self, stream: TextIO | None = None, interval_s: float = 0.5) -> None:
        self.stream = stream or sys.stdout
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s
        self._last, self._key, self._shown_t = "", None, -math.inf

    def show(self, line: str, t: float) -> bool:
        """Show ``line`` (the status at episode time ``t``) if it is due; True if shown."""
        key = status_key(line)
        if key == self._key:
            if t - self._shown_t < self.interval_s:
                return False
            if not self.tty and line.split(" | ")[1:] == self._last.split(" | ")[1:]:
                return False  # only the clock moved: nothing to log
        if self.tty:
            self.stream.write("\r" + line[:160].ljust(160))
            self.stream.flush()
        else:
            _log.info("%s", line)
        self._last, self._key, self._shown_t = line, key, t
        return True

    def message(self, text: str) -> None:
        """A message above the status line (an event, a mode change)."""
        if self.tty:
            self.stream.write("\r" + " " * 160 + "\r")
        _log.info("%s", text)
        self._key = None  # redraw the status under it

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


class RepeatFilter:
    """Shows a repeating message once per ``window_s`` of episode time, with a count.

    A fault that repeats every tick (a policy that keeps failing, a watchdog that keeps
    stopping) would otherwise print 15 lines a second and hide everything else. ``__call__``
    returns the text to show, or None while the same text repeats within the window; the next
    time it is shown it says how many times it was held back.
    """

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._seen: dict[str, tuple[float, int]] = {}  # text -> (time shown, held back since)

    def __call__(self, text: str, t: float) -> str | None:
        shown, held = self._seen.get(text, (None, 0))
        if shown is not None and t - shown < self.window_s:
            self._seen[text] = (shown, held + 1)
            return None
        self._seen[text] = (t, 0)
        return text if not held else f"{text} (repeated {held}x in {t - shown:.0f} s)"


class Display:
    """What the person sees each tick: events and mode changes (logged), the live status line
    (:mod:`assistron.app.ui`), the viewer's overlay, and the Rerun stream when asked for."""

    def __init__(
        self, loop: Any, viewer: Any, rerun: Any, rumble: Any = None, scene: Any = None
    ) -> None:
        self.loop, self.viewer, self.rerun, self.rumble = loop, viewer, rerun, rumble
        self.scene = scene
        self.line, self._mode = StatusLine(), None
        self._repeats = RepeatFilter()

    def show(self, rec: Any, obs: Mapping[str, Any], frame: dict[str, Any] | None) -> None:
        for e in rec.events:  # every event is in the log; the person sees repeats once per 5 s
            text = self._repeats(e, rec.t)
            if text is not None:
                self.line.message(f"[{rec.t:6.1f}s] {text}")
        if self.rumble is not None and handover_to_person(self._mode, rec):
            self.rumble()  # the person feels the handover (the authors' system does this too)
        if rec.mode != self._mode:
            self.line.message(f"[{rec.t:6.1f}s] mode {rec.mode.value.upper()}: {rec.reason}")
            self._mode = rec.mode
        text = status(rec, self.loop)
        self.line.show(text, rec.t)
        if self.viewer is not None and hasattr(self.viewer, "set_texts"):
            self.viewer.set_texts((None, None, "Assistron", text.replace(" | ", "\n")))
        if self.rerun is not None:
            images = (
                {}
                if frame is None
                else {"exterior_image": frame["exterior"], "wrist_image": frame["wrist"]}
            )
            self.rerun.log_tick(rec, {**images, "joint_position": obs["joint_position"]})
            self.rerun.log_status(text)

    def sync(self) -> None:
        if self.viewer is not None:
            if self.scene is not None and self.loop.obs is not None:
                self.scene.update(self.loop.obs)
            self.viewer.sync()

    def close(self) -> None:
        self.line.close()
