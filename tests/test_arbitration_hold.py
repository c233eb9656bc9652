"""The ``agree`` ASSIST hold (issue 22): it ends when the detector sees no interaction and the
prior's chunk goes the person's last way; the authors' timer stays the default."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.arbitration import (
    HOLD_RULES,
    Arbiter,
    ArbitrationConfig,
    ArbitrationInputs,
    Mode,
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
    assert ArbitrationConfig().assist_hold_rule == "timer" and HOLD_RULES == ("timer", "agree")
    arb = _arbiter("timer", hold=2)
    modes = [arb.step(ArbitrationInputs(0.1, 0.0, prior_qd=SAME)).mode for _ in range(3)]
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.AUTO]


def test_in_hold_is_only_the_idle_steps_of_the_hold():
    arb = _arbiter("agree", hold=2)
    assert not arb.in_hold(user_active=True)  # the person drives: no hold
    assert arb.in_hold(user_active=False)
    assert not Arbiter().in_hold(user_active=False)  # AUTO: nothing held


def test_config_checks_name_the_choices():
    with pytest.raises(ValueError, match="timer, agree"):
        ArbitrationConfig(assist_hold_rule="sometimes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"agree_min_cos must lie in \[-1, 1\]"):
        ArbitrationConfig(agree_min_cos=2.0)
    with pytest.raises(ValueError, match="prior_qd"):
        ArbitrationInputs(0.1, 0.0, prior_qd=np.array([np.nan] * 7))
