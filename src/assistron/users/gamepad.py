"""Gamepad encoder: what a person's thumbs do with a wanted twist, through the real Xbox map.

Speed caps and how far a person dares to push (``speed_fraction``), one stick at a time for
users who cannot work both, binary bumpers tapped sigma-delta style for slow vertical motion,
deadzones pushed past as people learn to, and button presses. The result goes through
:func:`assistron.teleop.mapping.twist_from_axes`, so the robot sees exactly what a pad sends.
"""

from __future__ import annotations

import math

import numpy as np

from assistron.core.interfaces import UserInput
from assistron.teleop.mapping import GamepadMap, axes_from_controls, twist_from_axes


def deflection(x: np.ndarray, top: float, speed_fraction: float) -> np.ndarray:
    """Stick deflection (unit disc) for velocity ``x`` at full-scale ``top``, capped at the
    fraction of full deflection the person dares to use."""
    d = x / top
    n = float(np.linalg.norm(d))
    return d * (speed_fraction / n) if n > speed_fraction else d


def one_stick(v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One hand at a time: keep translation or rotation, whichever deflection is larger."""
    if np.linalg.norm(v) >= np.linalg.norm(w):
        return v, np.zeros(3)
    return np.zeros(3), w


def tap(accumulator: float, wanted: float) -> tuple[bool, float]:
    """Sigma-delta tapping of an on/off bumper: press when the accumulated wanted upward
    deflection reaches 0.5; returns (pressed, new accumulator). Not wanting up resets it."""
    acc = accumulator + max(0.0, wanted)
    pressed = acc >= 0.5
    if pressed:
        acc -= 1.0
    if wanted <= 0:
        acc = 0.0
    return pressed, acc


def past_deadzone(x: float, y: float, deadzone: float) -> tuple[float, float]:
    """Stick position that, after the pad's rescaled radial deadzone, gives deflection (x, y)."""
    n = math.hypot(x, y)
    if n < 1e-6:
        return 0.0, 0.0
    k = (deadzone + n * (1.0 - deadzone)) / n
    return x * k, y * k


def past_trigger_deadzone(x: float, deadzone: float) -> float:
    """Trigger position that gives pull ``x`` after the trigger deadzone (0 stays 0)."""
    return 0.0 if x <= 1e-6 else deadzone + x * (1.0 - deadzone)


class GamepadEncoder:
    """Stateful (bumper taps) encoder from a twist + buttons to the pad's :class:`UserInput`."""

    def __init__(self, gmap: GamepadMap, speed_fraction: float, both_sticks: bool) -> None:
        self.gmap, self.speed_fraction, self.both_sticks = gmap, speed_fraction, both_sticks
        self.taps = [0.0, 0.0]

    def encode(
        self, twist: np.ndarray, grip: str | None, talk: bool, dare: float | None = None
    ) -> UserInput:
        """The pad's output for wanted ``twist``, a gripper button (``"a"``/``"b"``) and X.

        ``dare``: the deflection cap this tick (``humanizer.push_fraction``, when the robot
        does not follow); None: the person's usual ``speed_fraction``."""
        g = self.gmap
        cap = self.speed_fraction if dare is None else dare
        v = deflection(twist[:3], g.max_linear_speed, cap)
        w = deflection(twist[3:], g.max_angular_speed, cap)
        if not self.both_sticks:
            v, w = one_stick(v, w)
        pressed = []
        for i, (axis, button) in enumerate(((v, "lb"), (w, "rb"))):
            down, self.taps[i] = tap(self.taps[i], float(axis[2]))
            if down:
                pressed.append(button)
        if grip is not None:
            pressed.append(grip)
        if talk:
            pressed.append("x")
        axes, buttons = axes_from_controls(
            left=past_deadzone(-v[1], v[0], g.deadzone),
            right=past_deadzone(w[0], w[1], g.deadzone),
            left_trigger=past_trigger_deadzone(max(0.0, -v[2]), g.trigger_deadzone),
            right_trigger=past_trigger_deadzone(max(0.0, -w[2]), g.trigger_deadzone),
            pressed=pressed,
            gmap=g,
        )
        out_twist, gripper, talk_held = twist_from_axes(axes, buttons, g)
        return UserInput(twist=out_twist, gripper=gripper, talk=talk_held)
