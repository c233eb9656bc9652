"""Arbitration between the VLA and the user: Algorithm 1 of the paper as a state machine.

The system policy is ``pi_sys = (1 - I_int) pi_vla + I_int pi_shared`` (paper Eq. assistron) with

* ``I_int = I_ia or I_user``                                  (Eq. intervention_logic)
* ``I_ia  = (p_it > tau_it) and (|Δã_grip| > eps)``           (Eq. auto_trigger)
* ``Δã_grip = ã_grip^cache - q_grip``                          (Algorithm 1)
* ``I_user = (u != 0)``; a gripper-button press also counts as user activity.

Modes (logged every step): ``AUTO`` (query ``pi_vla``), ``ASSIST`` (run ``pi_shared`` with the
user's command), ``VOICE`` (push-to-talk held: hold still, record speech, then swap the prompt),
``STOP`` (e-stop, latched until :meth:`Arbiter.reset`). Priority: STOP > VOICE > ASSIST > AUTO.

Gripper authority. The VLA never actuates the gripper. Each VLA chunk's last-step gripper value
is cached (``ã_grip^cache = ã_last,grip``) and only used to detect the VLA's *intent*; the
executed gripper command is the user's (buttons: A grasp -> 1.0, B release -> 0.0) in ASSIST and
a *hold* otherwise. By default the hold is the last gripper command issued (initialised from
``q_grip``), not the measured ``q_grip`` that Algorithm 1 writes (``ã_grip <- q_grip``): when a
position-controlled gripper is closing, or is closed on an object, the measured position lags or
stops short of the target, and commanding it would stop the closing motion or slacken the grasp.
``ArbitrationConfig(gripper_hold="state")`` gives the literal behaviour.

Cache refresh (literal Algorithm 1). The cache is written only in the else-branch, i.e. only by
chunks of ``pi_vla`` queried in AUTO. A ``vla_grip_intent`` passed on a step that follows a
non-AUTO step is ignored (the chunk then came from ``pi_shared``, or from nowhere). Consequences:

1. The intent that triggered a hand-over is frozen during ASSIST; the VLA cannot cancel it by
   changing its mind. ASSIST ends only when the user closes the discrepancy with the gripper
   buttons (grasp/release done), or when ``p_it`` falls to ``tau_it`` or below, and the user idles.
2. Return to AUTO needs ``u == 0`` and (``|Δ| <= eps`` *or* ``p_it <= tau_it``). The paper's prose
   asks for all three (``|Δ| <= eps``, ``u == 0``, ``p_it <= tau_it``); that is sufficient, but the
   formula already returns control as soon as the grasp is complete and the user idles, even while
   ``p_it`` is still high -- the behaviour of the drawer demo ("the VLA instantly regains
   authority"). We implement the formula.
3. A grasp the VLA did not intend (manual grasp during reaching, cache still 0) leaves
   ``|Δ| > eps``; while ``p_it > tau_it`` the system then stays in ASSIST even with the user idle,
   because the cache cannot refresh outside AUTO. It leaves ASSIST once ``p_it`` drops.
4. After ASSIST the first AUTO step still uses the old cache until the next VLA chunk arrives.

Gripper convention: ``0`` open .. ``1`` closed (DROID). With binary intents and states a full
flip gives ``|Δ| ~ 1``; ``eps = 0.5`` is the threshold with the largest symmetric margin: it fires
for a flip even when intent or state are off by up to 0.5 (soft VLA outputs, partial closure) and
ignores noise below 0.5. Caveat: a gripper closed on a *wide* object reports a closedness that
may stay below 0.5 (e.g. a 65 mm avocado in an 85 mm Robotiq: ~0.24); then ``|Δ|`` never closes
by the gripper alone and control returns only when ``p_it`` drops. Callers with such objects
should pass a grasp-aware ``q_grip`` (e.g. 1.0 when the gripper reports an object).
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
