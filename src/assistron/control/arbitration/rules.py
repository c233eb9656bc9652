"""The arbitration's rules as pure functions of one step's signals (each tested alone in
``tests/test_arbitration*.py``): Eq. auto_trigger and Eq. intervention_logic, when the
detector can matter, and how each ASSIST hold rule (``HOLD_RULES``) ends."""

from __future__ import annotations

import numpy as np

#: The arbitration timers' defaults in seconds (see ``ArbitrationConfig``); 0 and 0 give the
#: paper's Algorithm 1 exactly.
ASSIST_HOLD_S = 1.0
HANDOVER_COOLDOWN_S = 2.0

HOLD_RULES = ("timer", "agree", "until_agree", "contact", "backoff")
"""How the ASSIST hold ends (``ArbitrationConfig.assist_hold_rule``): ``timer`` after
``assist_hold_steps`` idle steps (the authors' code); ``agree`` as soon as
:func:`hold_released` says the prior may drive again, at the latest after
``assist_hold_steps``; ``until_agree`` only when :func:`hold_released` says so (the arm
waits, still, while the prior's fresh chunk would go elsewhere than the person went), at the
latest after ``assist_hold_max_steps``; ``contact``: an ASSIST the detector handed over lasts
until :func:`contact_over` (the gripper changed and the detector sees no interaction), at the
latest ``assist_hold_max_steps`` after the person's last input; a takeover ends by the
timer; ``backoff``: the timer, doubled for each time in a row the person took the arm back
within ``RETAKE_S`` of AUTO resuming (:func:`backoff_hold_steps`, at most
``assist_hold_max_steps``; a new prompt, or AUTO driving ``RETAKE_S`` untouched, starts again
at the timer)."""

CLOCK_HOLDS = ("timer", "backoff")
"""The hold rules that read nothing but the clock: the loop feeds the others (``agree``,
``until_agree``, ``contact``) the detector and the prior's chunk on their hold steps."""

RETAKE_S = 4.0
"""A takeover this soon after AUTO resumed is a *retake*: the person did not want the arm back
(the ``backoff`` hold; ``experiments.switches`` counts them the same way)."""


def intent_unresolved(steps: int, delta_grip: float, eps: float, limit: int | None) -> int:
    """The count behind ``ArbitrationConfig.intent_handover_steps``: AUTO steps in a row with
    the VLA's gripper intent unresolved (``|delta_grip| > eps``); 0 when it is resolved, and
    always 0 with ``limit`` None (off). A handover is due when the count reaches ``limit``."""
    if limit is None or abs(delta_grip) <= eps:
        return 0
    return steps + 1


def backoff_hold_steps(base: int, retakes: int, cap: int) -> int:
    """The ``backoff`` hold: ``base`` steps doubled for each retake in a row, at most ``cap``
    (and never below ``base``)."""
    return max(base, min(cap, base * 2 ** max(0, min(retakes, 30))))


def user_is_active(user_command: np.ndarray | None, user_gripper: float | None = None) -> bool:
    """``I_user = I(u != 0)``; a gripper-button press (``user_gripper`` not None) also counts."""
    if user_gripper is not None:
        return True
    if user_command is None:
        return False
    return bool(np.any(np.asarray(user_command) != 0))


def intervention_indicator(
    p_it: float | None,
    cached_grip: float,
    q_grip: float,
    user_active: bool,
    tau_it: float = 0.5,
    eps: float = 0.5,
) -> tuple[bool, bool, bool]:
    """Return ``(I_ia, I_user, I_int)`` of Eq. auto_trigger and Eq. intervention_logic.

    ``p_it = None`` (not evaluated) gives ``I_ia = 0``."""
    delta = cached_grip - q_grip
    i_ia = bool(p_it is not None and p_it > tau_it and abs(delta) > eps)
    i_user = bool(user_active)
    return i_ia, i_user, i_ia or i_user


def detector_can_matter(
    cached_grip: float, q_grip: float, user_decides: bool, eps: float = 0.5
) -> bool:
    """Whether ``p_it`` can change the mode this tick: it enters only through ``I_ia``, which
    needs ``|cached_grip - q_grip| > eps``, and only when nothing else decides the mode
    (``user_decides``: an active user, whose ``I_user = 1`` gives ``I_int = 1`` whatever
    ``I_ia`` is; push-to-talk; an e-stop)."""
    return abs(cached_grip - q_grip) > eps and not user_decides


def hold_released(
    p_it: float | None,
    prior_qd: np.ndarray | None,
    user_qd: np.ndarray | None,
    tau_it: float = 0.5,
    min_cos: float = 0.5,
) -> bool:
    """The ``agree`` ASSIST hold ends: the detector sees no interaction (``p_it`` evaluated
    and ``<= tau_it``) and the prior's chunk agrees with the person's last direction (cosine
    of its joint velocity with the person's last non-zero command ``>= min_cos``). Anything
    not known (``p_it`` not evaluated, no prior chunk, no command yet, a zero vector) keeps
    the hold."""
    if p_it is None or p_it > tau_it or prior_qd is None or user_qd is None:
        return False
    a = np.asarray(prior_qd, dtype=float).reshape(-1)
    b = np.asarray(user_qd, dtype=float).reshape(-1)
    norm = float(np.linalg.norm(a) * np.linalg.norm(b))
    if a.shape != b.shape or norm <= 1e-12:
        return False
    return float(a @ b) / norm >= min_cos


def contact_over(
    grip_at_entry: float, q_grip: float, p_it: float | None, tau_it: float = 0.5
) -> bool:
    """The ``contact`` ASSIST hold ends: the gripper changed state since the handover (the
    grasp or release it asked for was done: the binarized gripper differs) and the detector,
    evaluated, sees no interaction (``p_it <= tau_it``). Not evaluated keeps the hold."""
    changed = (grip_at_entry >= 0.5) != (q_grip >= 0.5)
    return changed and p_it is not None and p_it <= tau_it
