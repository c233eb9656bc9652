"""How a person's hand turns an intended twist into stick motion: pure functions.

Reaction delay (a delay line), heading noise (a slowly varying random rotation of the commanded
directions), a first-order lag of the stick, and pushing harder when the robot does not follow.
:class:`Humanizer` holds the state between ticks and applies them in that order.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from assistron.core.kinematics import axis_angle

PUSH_RAMP_S = 3.0
"""Seconds of a robot not following before a simulated user pushes the stick fully."""

HEADING_MEMORY, HEADING_INNOVATION = 0.95, 0.05
"""The heading-noise process is AR(1): ``h <- 0.95 h + 0.05 draw`` each tick."""


def push_level(stuck_s: float) -> float:
    """How far a person has gone from their usual stick toward full deflection (0 .. 1) after
    ``stuck_s`` of the robot not following: linear over ``PUSH_RAMP_S``."""
    return min(1.0, max(0.0, stuck_s) / PUSH_RAMP_S)


def push_fraction(speed_fraction: float, stuck_s: float) -> float:
    """The stick deflection a person dares now (rule R1, docs/calibration.md): their usual
    ``speed_fraction`` while the robot follows, rising to full deflection (1) over
    ``PUSH_RAMP_S`` of it not following."""
    return speed_fraction + push_level(stuck_s) * (1.0 - speed_fraction)


def push_through(
    twist: np.ndarray, max_linear: float, max_angular: float, stuck_s: float
) -> np.ndarray:
    """A person pushes the stick harder when the robot does not follow it (rule R1).

    ``stuck_s`` is how long the robot has moved at less than half the commanded speed (as
    under posterior blending, when a confident VLA prior resists the command). The wanted
    motion then gets a floor on its stick deflection that grows from nothing to full
    deflection (``max_linear`` m/s, ``max_angular`` rad/s) over ``PUSH_RAMP_S``, in its own
    direction; a robot that follows (Direct joystick) gets none. The deflection cap that goes
    with it is :func:`push_fraction`.
    """
    out = np.array(twist, dtype=float)
    level = push_level(stuck_s)
    if level <= 0.0:
        return out
    for part, top in ((slice(0, 3), max_linear), (slice(3, 6), max_angular)):
        n = float(np.linalg.norm(out[part]))
        floor = level * top
        if 1e-6 < n < floor:
            out[part] *= floor / n
    return out


def next_heading(heading: np.ndarray, draw: np.ndarray) -> np.ndarray:
    """One step of the heading-noise process: ``0.95 h + 0.05 draw`` (a rotation vector)."""
    return HEADING_MEMORY * heading + HEADING_INNOVATION * draw


def heading_rotation(heading: np.ndarray) -> np.ndarray:
    """The rotation matrix of the rotation vector ``heading`` (identity when ~0)."""
    ang = float(np.linalg.norm(heading))
    return axis_angle(heading, ang) if ang > 1e-9 else np.eye(3)


def rotate_twist(rot: np.ndarray, twist: np.ndarray, gain: float) -> np.ndarray:
    """Both halves of a twist rotated by ``rot`` and scaled by the person's ``gain``."""
    return np.concatenate([rot @ twist[:3], rot @ twist[3:]]) * gain


def lag_alpha(dt: float, tau: float) -> float:
    """Per-tick blend of a first-order lag with time constant ``tau`` (1 = no lag)."""
    return 1.0 if tau == 0 else 1.0 - math.exp(-dt / tau)


class Humanizer:
    """Delay line + heading noise + lag, one :meth:`step` per tick (draws from ``rng``)."""

    def __init__(
        self,
        delay_steps: int,
        heading_noise_deg: float,
        lag_tau_s: float,
        gain: float,
        dt: float,
        rng: np.random.Generator,
    ) -> None:
        self.line: deque = deque(maxlen=max(0, delay_steps) + 1)
        self.sigma = math.radians(heading_noise_deg)
        self.alpha = lag_alpha(dt, lag_tau_s)
        self.gain, self.rng = gain, rng
        self.heading = np.zeros(3)
        self.twist = np.zeros(6)

    def step(self, twist: np.ndarray) -> np.ndarray:
        """The stick twist this tick for the intended ``twist``."""
        self.line.append(twist)
        delayed = self.line[0]
        self.heading = next_heading(self.heading, self.rng.normal(0, self.sigma * 4.5, 3))
        noisy = rotate_twist(heading_rotation(self.heading), delayed, self.gain)
        self.twist = self.twist + self.alpha * (noisy - self.twist)
        return self.twist
