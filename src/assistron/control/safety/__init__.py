"""Safety layer between every policy and every robot (simulation included).

Commands are DROID actions: ``dof`` joint velocities (rad/s) followed by one gripper position
(0 open .. 1 closed), executed at ``1/dt`` Hz (15 Hz). :class:`SafetyFilter` turns any command
into one that is finite and within limits, and says what it changed and why. Joints are numbered
from 1 in messages (Franka's A1..A7), array indices from 0. Rules, highest priority first: stop
events (exactly zero velocity), joint position limits with a braking envelope, the workspace box,
velocity limits (uniform scaling), acceleration limits; the gripper is clipped to [0, 1].
Malformed inputs raise ``ValueError`` naming the argument. One class per rule in
:mod:`assistron.control.safety.rules`, limits in :mod:`assistron.control.safety.config` (defaults:
:data:`assistron.core.robot_specs.PANDA`, velocity at half speed), state in
:mod:`assistron.control.safety.filter`; ``docs/decisions.md`` has each rule's exact form and why.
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
