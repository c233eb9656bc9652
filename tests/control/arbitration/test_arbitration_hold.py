"""The ASSIST hold rules (arbitration.HOLD_RULES) and the detector's hysteresis, each on hand-made
inputs: ``agree`` ends early when the detector sees no interaction and the prior's chunk goes
the person's last way; ``until_agree`` ends only then (or at its cap); ``contact`` keeps a
handover until the gripper changed and the detector sees no interaction; the authors' timer
stays the default."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.control.arbitration import (
    HOLD_RULES,
    Arbiter,
    ArbitrationConfig,
    ArbitrationInputs,
    Mode,
    contact_over,
    hold_released,
)

U = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # the person's command (joint velocity)
SAME, OTHER = np.array([0.2, 0.01, 0, 0, 0, 0, 0]), np.array([-0.1, 0.1, 0, 0, 0, 0, 0])


def test_hold_released_needs_no_interaction_and_an_agreeing_prior():
    assert hold_released(0.1, SAME, U)
    assert not hold_released(0.9, SAME, U)  # the detector still sees an interaction
    assert hold_released(0.5, SAME, U)  # p_it == tau_it: no interaction, as for I_ia
    assert not hold_released(0.1, OTHER, U)  # the prior would go elsewhere
    assert not hold_released(None, SAME, U)  # p_it not evaluated: keep holding
    assert not hold_released(0.1, None, U)  # no prior chunk
    assert not hold_released(0.1, SAME, None)  # no command seen yet
    assert not hold_released(0.1, np.zeros(7), U)  # a standing prior agrees with nothing
    assert not hold_released(0.1, SAME[:6], U)  # shapes differ
    cos = float(SAME @ U) / (np.linalg.norm(SAME) * np.linalg.norm(U))
    assert hold_released(0.1, SAME, U, min_cos=cos - 1e-6)
    assert not hold_released(0.1, SAME, U, min_cos=min(1.0, cos + 1e-6))


def _arbiter(rule: str, hold: int = 5) -> Arbiter:
    cfg = ArbitrationConfig(
        assist_hold_steps=hold, handover_cooldown_steps=0, assist_hold_rule=rule
    )
    arb = Arbiter(cfg)
    assert arb.step(ArbitrationInputs(0.1, 0.0, user_command=U)).mode is Mode.ASSIST
    return arb


def test_agree_hold_ends_at_once_when_the_prior_agrees_and_nothing_interacts():
    arb = _arbiter("agree")
    assert arb.in_hold(user_active=False)
    assert arb.step(ArbitrationInputs(0.1, 0.0, prior_qd=SAME)).mode is Mode.AUTO


def test_agree_hold_goes_on_while_interacting_or_disagreeing_then_times_out():
    arb = _arbiter("agree", hold=3)
    i = ArbitrationInputs
    steps = [
        i(0.9, 0.0, prior_qd=SAME),
        i(0.1, 0.0, prior_qd=OTHER),
        i(None, 0.0),
        i(0.1, 0.0, prior_qd=OTHER),
        i(0.1, 0.0, prior_qd=OTHER),
    ]
    modes = [arb.step(s).mode for s in steps]
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.ASSIST, Mode.AUTO, Mode.AUTO]


def test_the_timer_rule_ignores_the_prior_and_is_the_default():
    assert ArbitrationConfig().assist_hold_rule == "timer" and HOLD_RULES[:2] == ("timer", "agree")
    arb = _arbiter("timer", hold=2)
    modes = [arb.step(ArbitrationInputs(0.1, 0.0, prior_qd=SAME)).mode for _ in range(3)]
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.AUTO]


def test_in_hold_is_only_the_idle_steps_of_the_hold():
    arb = _arbiter("agree", hold=2)
    assert not arb.in_hold(user_active=True)  # the person drives: no hold
    assert arb.in_hold(user_active=False)
    assert not Arbiter().in_hold(user_active=False)  # AUTO: nothing held


def test_config_checks_name_the_choices():
    with pytest.raises(ValueError, match="timer, agree, until_agree, contact"):
        ArbitrationConfig(assist_hold_rule="sometimes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"agree_min_cos must lie in \[-1, 1\]"):
        ArbitrationConfig(agree_min_cos=2.0)
    with pytest.raises(ValueError, match="prior_qd"):
        ArbitrationInputs(0.1, 0.0, prior_qd=np.array([np.nan] * 7))
    with pytest.raises(ValueError, match=r"tau_it_release must lie in \[0, tau_it"):
        ArbitrationConfig(tau_it_release=0.7)


def test_until_agree_waits_past_the_timer_while_the_prior_disagrees_up_to_its_cap():
    cfg = ArbitrationConfig(
        assist_hold_steps=2,
        handover_cooldown_steps=0,
        assist_hold_rule="until_agree",
        assist_hold_max_steps=4,
    )
    arb = Arbiter(cfg)
    arb.step(ArbitrationInputs(0.1, 0.0, user_command=U))
    assert arb.holds_past_timer() and arb.in_hold(user_active=False)
    other = [arb.step(ArbitrationInputs(0.1, 0.0, prior_qd=OTHER)).mode for _ in range(5)]
    assert other == [Mode.ASSIST] * 4 + [Mode.AUTO]  # the cap, not the 2-step timer
    arb = Arbiter(cfg)
    arb.step(ArbitrationInputs(0.1, 0.0, user_command=U))
    assert arb.step(ArbitrationInputs(0.1, 0.0, prior_qd=SAME)).mode is Mode.AUTO


def test_contact_over_needs_the_gripper_changed_and_no_interaction():
    assert contact_over(0.0, 1.0, 0.2)  # grasped, the detector sees nothing left to do
    assert not contact_over(0.0, 1.0, 0.9)  # grasped, but still at the interaction
    assert not contact_over(0.0, 0.0, 0.1)  # nothing grasped yet
    assert not contact_over(1.0, 1.0, 0.1)
    assert contact_over(1.0, 0.0, 0.4)  # released
    assert not contact_over(0.0, 1.0, None)  # not evaluated: keep the hold


def _handed_over(rule: str, hold: int = 2, cap: int = 6) -> Arbiter:
    cfg = ArbitrationConfig(
        assist_hold_steps=hold,
        handover_cooldown_steps=0,
        assist_hold_rule=rule,
        assist_hold_max_steps=cap,
    )
    arb = Arbiter(cfg)
    arb.step(ArbitrationInputs(0.1, 0.0, vla_grip_intent=1.0))  # AUTO: the VLA wants to grasp
    d = arb.step(ArbitrationInputs(0.9, 0.0))
    assert d.mode is Mode.ASSIST and d.i_ia and not d.i_user  # the detector handed over
    return arb


def test_contact_hold_keeps_a_handover_until_the_grasp_is_done_and_seen():
    arb = _handed_over("contact")
    arb.step(ArbitrationInputs(0.9, 0.0, user_gripper=1.0))  # the person presses A
    i = ArbitrationInputs
    modes = [arb.step(s).mode for s in (i(0.9, 1.0), i(None, 1.0), i(0.9, 1.0), i(0.2, 1.0))]
    # closed: |cache - q_grip| closes, so Algorithm 1 would return at once; the contact rule
    # waits for the detector (past the 2-step timer), then lets go
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.ASSIST, Mode.AUTO]


def test_contact_hold_ends_by_the_timer_after_a_takeover_and_by_the_cap_after_a_handover():
    arb = _arbiter("contact", hold=2)  # the person took over: the timer
    modes = [arb.step(ArbitrationInputs(0.9, 0.0)).mode for _ in range(3)]
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.AUTO]
    arb = _handed_over("contact", cap=3)
    arb.step(ArbitrationInputs(0.9, 0.0, user_gripper=1.0))
    modes = [arb.step(ArbitrationInputs(0.9, 1.0)).mode for _ in range(5)]
    assert modes[:3] == [Mode.ASSIST] * 3 and modes[-1] is Mode.AUTO


def test_hysteresis_keeps_the_interaction_down_to_the_release_threshold():
    cfg = ArbitrationConfig(assist_hold_steps=0, handover_cooldown_steps=0, tau_it_release=0.3)
    arb = Arbiter(cfg)
    arb.step(ArbitrationInputs(0.1, 0.0, vla_grip_intent=1.0))
    i = ArbitrationInputs
    modes = [arb.step(s).mode for s in (i(0.6, 0.0), i(0.45, 0.0), i(0.35, 0.0), i(0.25, 0.0))]
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.ASSIST, Mode.AUTO]
    arb = Arbiter(cfg)
    arb.step(ArbitrationInputs(0.1, 0.0, vla_grip_intent=1.0))
    assert arb.step(ArbitrationInputs(0.45, 0.0)).mode is Mode.AUTO  # entering needs tau_it


def test_backoff_hold_doubles_per_retake_up_to_its_cap():
    from assistron.control.arbitration import backoff_hold_steps

    assert [backoff_hold_steps(15, k, 120) for k in range(5)] == [15, 30, 60, 120, 120]
    assert backoff_hold_steps(15, 0, 5) == 15  # never below the timer
    assert backoff_hold_steps(15, 10**6, 150) == 150


def _idle_until(arb: Arbiter, mode: Mode, most: int = 500) -> int:
    """Idle steps until the arbiter is in ``mode``."""
    for k in range(1, most + 1):
        if arb.step(ArbitrationInputs(0.1, 0.0)).mode is mode:
            return k
    raise AssertionError(f"never {mode}")


def test_backoff_hold_grows_with_quick_retakes_and_starts_over_after_auto_drives():
    cfg = ArbitrationConfig(
        assist_hold_steps=5,
        handover_cooldown_steps=0,
        assist_hold_rule="backoff",
        assist_hold_max_steps=18,
    )
    arb = Arbiter(cfg)
    lengths = []
    for _ in range(4):  # drive, let go, and take the arm back 2 steps after AUTO resumes
        assert arb.step(ArbitrationInputs(0.1, 0.0, user_command=U)).mode is Mode.ASSIST
        lengths.append(_idle_until(arb, Mode.AUTO))
        arb.step(ArbitrationInputs(0.1, 0.0))
    assert lengths == [6, 11, 19, 19]  # 5, 10, 18 (capped) idle steps held, then AUTO
    # AUTO drives untouched for RETAKE_S: the next hold is the timer again
    for _ in range(61):
        assert arb.step(ArbitrationInputs(0.1, 0.0)).mode is Mode.AUTO
    arb.step(ArbitrationInputs(0.1, 0.0, user_command=U))
    assert _idle_until(arb, Mode.AUTO) == 6


def test_backoff_counts_a_retake_however_long_the_last_cycle_was():
    # drive 50 steps, hold 15 (30 after one retake): a cycle longer than RETAKE_S (60 steps)
    # must not clear the count when AUTO resumes
    cfg = ArbitrationConfig(
        assist_hold_steps=15, handover_cooldown_steps=0, assist_hold_rule="backoff"
    )
    arb = Arbiter(cfg)
    holds = []
    for _ in range(3):
        for _ in range(50):
            arb.step(ArbitrationInputs(0.1, 0.0, user_command=U))
        holds.append(_idle_until(arb, Mode.AUTO) - 1)
        arb.step(ArbitrationInputs(0.1, 0.0))
    assert holds == [15, 30, 60]


def test_backoff_hold_starts_over_with_a_new_prompt():
    cfg = ArbitrationConfig(
        assist_hold_steps=5, handover_cooldown_steps=0, assist_hold_rule="backoff"
    )
    arb = Arbiter(cfg)
    for _ in range(2):
        arb.step(ArbitrationInputs(0.1, 0.0, user_command=U))
        _idle_until(arb, Mode.AUTO)
    assert arb.timer_steps() == 10  # one retake so far (the first ASSIST was no retake)
    arb.step(ArbitrationInputs(0.1, 0.0, talk_button=True))
    arb.step(ArbitrationInputs(0.1, 0.0, transcript="put the marker in the red cup"))
    assert arb.timer_steps() == 5


def test_intent_unresolved_counts_auto_steps_with_the_gripper_intent_open():
    from assistron.control.arbitration import intent_unresolved

    assert intent_unresolved(3, 1.0, 0.5, 10) == 4
    assert intent_unresolved(3, 0.2, 0.5, 10) == 0  # resolved: the gripper did it
    assert intent_unresolved(3, 1.0, 0.5, None) == 0  # off (the paper's Algorithm 1)


def test_an_unresolved_gripper_intent_hands_over_only_when_asked_to():
    def modes(limit):
        cfg = ArbitrationConfig(handover_cooldown_steps=0, intent_handover_steps=limit)
        arb = Arbiter(cfg)
        first = arb.step(ArbitrationInputs(0.1, 0.0, vla_grip_intent=1.0))
        return [first] + [arb.step(ArbitrationInputs(0.1, 0.0)) for _ in range(8)]

    assert all(d.mode is Mode.AUTO for d in modes(None))  # p_it 0.1: the paper never hands over
    got = modes(5)
    assert [d.mode for d in got[:4]] == [Mode.AUTO] * 4  # the 5th such step hands over
    assert got[4].mode is Mode.ASSIST and got[4].i_ia and not got[4].i_user
    assert "gripper intent unresolved for 5 steps" in got[4].reason
    assert all(d.mode is Mode.ASSIST for d in got[5:])  # it lasts until someone resolves it
    with pytest.raises(ValueError, match="intent_handover_steps must be >= 1"):
        ArbitrationConfig(intent_handover_steps=0)
