"""Safety layer between every policy and every robot (simulation included).

Commands are DROID actions: ``dof`` joint velocities (rad/s) followed by one gripper position
(0 open .. 1 closed), executed at ``1/dt`` Hz (15 Hz). :class:`SafetyFilter` turns any command
into one that is finite and within limits, and says what it changed and why. Joints are numbered
from 1 in messages (Franka's A1..A7), array indices from 0.

Rules, in priority order (a higher rule wins where two cannot both hold):

1. **Stop events give exactly zero velocity** (gripper held): latched e-stop (until
   :meth:`SafetyFilter.reset`), non-finite values anywhere in the inputs (the whole command is
   rejected), and the watchdog (no :meth:`SafetyFilter.heartbeat` within ``watchdog_periods``
   control periods). Zero is always inside the position and velocity bounds, but it may exceed
   the acceleration limit: a stop is a stop.
2. **Joint position limits** with a margin: the next position ``q + qd*dt`` never enters the
   band of width ``position_margin`` at either limit, and a joint inside that band (or beyond the
   limit) may only move away from it. The bound includes a braking envelope: the velocity toward
   a limit is capped so that the joint can still stop before the margin while decelerating at the
   acceleration limit (``v^2 / (2a) + v*dt <= d``). Starting from a state inside this envelope the
   acceleration limit therefore never has to be broken to respect the position limit; from a
   state outside it (e.g. a hand-over to this filter at full speed near a limit) position safety
   wins and the acceleration excess is reported. Clipping here is per joint, so other joints keep
   moving along a limit (uniform scaling would freeze the whole arm as soon as one joint touches
   its margin, which makes a joystick user unable to slide away).
3. **Workspace** (Cartesian box for the TCP): if the predicted next TCP position is outside the
   box, the velocity is zeroed. With a forward-kinematics callable the prediction uses the filtered
   velocity, and a command that brings an already-outside TCP closer to the box is let through
   (recovery); with only a caller-supplied ``tcp_next`` no such judgement is possible.
4. **Velocity limits**: the whole vector is scaled uniformly by the largest factor that brings
   every joint within its limit, so the joint-space direction (and, to first order, the Cartesian
   direction of the user's twist) is kept; per-joint clipping would bend the path.
5. **Acceleration limits** relative to the previous command: the change ``qd - qd_prev`` is scaled
   uniformly (keeping the direction of the change) to fit ``|Δqd_i| <= a_i*dt``.

The gripper is clipped to [0, 1]. Malformed inputs (shape, dtype) raise ``ValueError`` naming the
argument; they are programming errors, not robot states.

The rules are small objects applied in this order (:mod:`assistron.control.safety.rules`, one class
each: ``EStop``, ``RejectNonFinite``, ``Watchdog``, ``VelocityLimit``, ``AccelerationLimit``,
``PositionLimit``, ``Workspace``, ``GripperRange``): stop events first (a stop ends the chain),
then velocity, acceleration, position (which may undo the acceleration limit, reported), the
workspace (which may zero the velocity) and the gripper. The limits live in
:mod:`assistron.control.safety.config`, the state in :mod:`assistron.control.safety.filter`.

Defaults are the Franka Panda's datasheet limits (:data:`assistron.core.robot_specs.PANDA`; any
arm's with :meth:`SafetyConfig.for_robot`). The velocity limits are scaled by
``velocity_scale = 0.5`` for assistive use: a robot next to a person with motor impairments
should not move at the arm's maximum speed, and a joystick user cannot react to it; at 15 Hz half
speed is still ~0.07-0.09 rad per step. Acceleration limits are used at ``acceleration_scale=1``.
"""

from __future__ import annotations

from assistron.control.safety.config import SafeCommand, SafetyConfig, Violation
from assistron.control.safety.filter import SafetyFilter
from assistron.control.safety.rules import (
    RULE_ORDER,
    AccelerationLimit,
    EStop,
    FilterInput,
    GripperRange,
    PositionLimit,
    RejectNonFinite,
    Rule,
    RuleResult,
    VelocityLimit,
    Watchdog,
    Workspace,
    braking_velocity,
    clip_acceleration,
    clip_velocity_uniform,
    position_velocity_bounds,
    rules_for,
)

__all__ = [
    "RULE_ORDER",
    "AccelerationLimit",
    "EStop",
    "FilterInput",
    "GripperRange",
    "PositionLimit",
    "RejectNonFinite",
    "Rule",
    "RuleResult",
    "SafeCommand",
    "SafetyConfig",
    "SafetyFilter",
    "VelocityLimit",
    "Violation",
    "Watchdog",
    "Workspace",
    "braking_velocity",
    "clip_acceleration",
    "clip_velocity_uniform",
    "position_velocity_bounds",
    "rules_for",
]
