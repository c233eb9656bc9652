"""Arbitration between the VLA and the user: Algorithm 1 of the paper as a state machine.

``pi_sys = (1 - I_int) pi_vla + I_int pi_shared`` (Eq. assistron), ``I_int = I_ia or I_user``,
``I_ia = (p_it > tau_it) and (|Δã_grip| > eps)``, ``Δã_grip = ã_grip^cache - q_grip``,
``I_user = (u != 0)`` (a gripper-button press counts too). Modes (logged every step): ``AUTO``
(query ``pi_vla``), ``ASSIST`` (``pi_shared`` with the user's command), ``VOICE`` (push-to-talk:
hold still, then swap the prompt), ``STOP`` (latched until :meth:`Arbiter.reset`); priority
STOP > VOICE > ASSIST > AUTO. The VLA never actuates the gripper: its chunk's last gripper value
is cached as its intent, refreshed only by AUTO chunks; the user's buttons (A grasp -> 1.0,
B release -> 0.0) drive it in ASSIST, a hold otherwise (``ArbitrationConfig.gripper_hold``).
Gripper convention: 0 open .. 1 closed (DROID), ``eps = 0.5``. ``docs/decisions.md`` has the
cache, hold and return-to-AUTO rules with their consequences.
"""

from assistron.control.arbitration.arbiter import (
    Arbiter,
    ArbitrationConfig,
    ArbitrationDecision,
    ArbitrationInputs,
)
from assistron.control.arbitration.rules import (
    ASSIST_HOLD_S,
    CLOCK_HOLDS,
    HANDOVER_COOLDOWN_S,
    HOLD_RULES,
    RETAKE_S,
    backoff_hold_steps,
    contact_over,
    detector_can_matter,
    hold_released,
    intent_unresolved,
    intervention_indicator,
    user_is_active,
)
from assistron.core.interfaces import Mode

__all__ = [
    "ASSIST_HOLD_S",
    "CLOCK_HOLDS",
    "HANDOVER_COOLDOWN_S",
    "HOLD_RULES",
    "RETAKE_S",
    "Arbiter",
    "ArbitrationConfig",
    "ArbitrationDecision",
    "ArbitrationInputs",
    "Mode",
    "backoff_hold_steps",
    "contact_over",
    "detector_can_matter",
    "hold_released",
    "intent_unresolved",
    "intervention_indicator",
    "user_is_active",
]
