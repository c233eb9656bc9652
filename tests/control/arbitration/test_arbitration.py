"""Tests for assistron.control.arbitration: Algorithm 1, the paper's two demonstrations, VOICE,
STOP."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistron.control.arbitration import (
    ASSIST_HOLD_S,
    HANDOVER_COOLDOWN_S,
    Arbiter,
    ArbitrationConfig,
    ArbitrationInputs,
    Mode,
    intervention_indicator,
    user_is_active,
)

A, V, S, X = Mode.AUTO, Mode.ASSIST, Mode.VOICE, Mode.STOP
U = np.array([0.0, 0.02, 0.0, 0.0, 0.0, 0.0])  # a small user twist
#: Algorithm 1 as the paper writes it (no hold / cooldown timers): the paper's demonstrations.
ALG1 = ArbitrationConfig(assist_hold_steps=0, handover_cooldown_steps=0)
GRASP, RELEASE = 1.0, 0.0


def inp(p_it, q_grip, **kw) -> ArbitrationInputs:
    return ArbitrationInputs(p_it=p_it, q_grip=q_grip, **kw)


def run(arbiter, script):
    return [arbiter.step(s) for s in script]


def modes(decisions):
    return [d.mode for d in decisions]


def segments(ms):
    """Collapse consecutive equal modes: [A, A, V, A] -> [A, V, A]."""
    return [m for m, _ in itertools.groupby(ms)]


# ------------------------------------------------------------------ pure indicator


@pytest.mark.parametrize(
    ("p_it", "cache", "q", "user", "expected"),
    [
        (0.9, 1.0, 0.0, False, (True, False, True)),  # interaction + VLA wants to grasp
        (0.9, 0.0, 0.0, False, (False, False, False)),  # near object, VLA not grasping
        (0.2, 1.0, 0.0, False, (False, False, False)),  # VLA wants to grasp, far away
        (0.5, 1.0, 0.0, False, (False, False, False)),  # p_it == tau: strict inequality
        (0.9, 0.5, 0.0, False, (False, False, False)),  # |Δ| == eps: strict inequality
        (0.9, 0.0, 1.0, False, (True, False, True)),  # VLA wants to release
        (0.1, 0.0, 0.0, True, (False, True, True)),  # manual override
    ],
)
def test_intervention_indicator_truth_table(p_it, cache, q, user, expected):
    assert intervention_indicator(p_it, cache, q, user, tau_it=0.5, eps=0.5) == expected


def test_user_is_active():
    assert not user_is_active(None)
    assert not user_is_active(np.zeros(6))
    assert user_is_active(np.array([0.0, 0.0, 1e-9]))
    assert user_is_active(None, user_gripper=0.0)  # a release press counts too


# ------------------------------------------------------------------ paper demonstrations


def test_drawer_opening_demo():
    """Sec. 5.3 (a): Auto approach; p_it > 0.5 alone keeps Auto; VLA grasp intent -> Assist;
    user corrects and presses A; gripper closes, user idle -> Auto; VLA pulls the drawer."""
    arb = Arbiter(ALG1, prompt="open the drawer")
    script = [
        # approach (Auto), VLA chunks keep the gripper open
        inp(0.1, 0.0, vla_grip_intent=0.0),
        inp(0.2, 0.0),
        inp(0.4, 0.0, vla_grip_intent=0.0),
        # (i) close to the handle: p_it > 0.5 but no grasp intent -> still Auto
        inp(0.7, 0.0),
        inp(0.8, 0.0, vla_grip_intent=0.0),
        # (ii) the VLA initiates a grasp: cached 1 vs q 0 -> Assist
        inp(0.85, 0.0, vla_grip_intent=1.0),
        # the user corrects the misaligned pose (the shared policy's chunk is not pi_vla's)
        inp(0.9, 0.0, user_command=U, vla_grip_intent=0.0),
        inp(0.9, 0.0, user_command=U),
        inp(0.9, 0.0, user_command=U),
        # user stops and presses A
        inp(0.9, 0.0, user_gripper=GRASP),
        # gripper closing, user idle, still inside the interaction window -> Assist (I_ia)
        inp(0.9, 0.2),
        inp(0.85, 0.45),
        # (iii) grasp complete: |Δ| <= eps, user idle -> Auto, p_it falls
        inp(0.6, 0.8),
        inp(0.3, 0.95, vla_grip_intent=1.0),
        # (iv) the VLA pulls the drawer
        inp(0.2, 0.95),
        inp(0.1, 0.95, vla_grip_intent=1.0),
    ]
    ds = run(arb, script)
    assert modes(ds) == [A, A, A, A, A, V, V, V, V, V, V, V, A, A, A, A]
    assert segments(modes(ds)) == [A, V, A]
    # keyframe (i): proximity alone does not trigger
    assert not ds[3].i_ia and "p_it 0.70 > 0.5" in ds[3].reason
    # keyframe (ii): the automatic trigger, not the user, caused the hand-over
    assert ds[5].i_ia and not ds[5].i_user and "interaction" in ds[5].reason
    # the shared policy's gripper value did not overwrite the frozen intent
    assert ds[6].cached_grip == 1.0 and "ignored" in ds[6].reason
    # the VLA never actuated the gripper: it stays open until the user presses A
    assert [d.gripper_command for d in ds[:9]] == [0.0] * 9
    # after A the closing command is held, also in Auto (no slackening to q_grip)
    assert all(d.gripper_command == 1.0 for d in ds[9:])
    # only the Auto steps query pi_vla; Assist steps use pi_shared
    assert all(d.query_vla == (d.mode is A) and d.use_shared == (d.mode is V) for d in ds)
    assert not any(d.hold for d in ds)


def test_drawer_control_returns_instantly_even_while_p_it_is_high():
    """Eq. auto_trigger is a conjunction: once the grasp closes |Δ|, the user's idleness alone
    returns control ("the VLA instantly regains authority"), whatever p_it is."""
    arb = Arbiter(ALG1)
    run(arb, [inp(0.9, 0.0, vla_grip_intent=1.0), inp(0.9, 0.0, user_gripper=GRASP)])
    d = arb.step(inp(0.95, 1.0))
    assert d.mode is A and not d.i_int


def test_pen_insertion_demo_two_handovers():
    """Sec. 5.3 (b): Assist for the grasp, Auto for transport, second Assist when the VLA
    prepares to release above the cup, manual release, Auto."""
    arb = Arbiter(ALG1, prompt="put the marker in the red cup")
    script = [
        inp(0.1, 0.0, vla_grip_intent=0.0),  # approach
        inp(0.3, 0.0),
        inp(0.7, 0.0, vla_grip_intent=1.0),  # (i)->(ii) VLA wants to grasp the pen -> Assist
        inp(0.8, 0.0, user_command=U),
        inp(0.8, 0.0, user_gripper=GRASP),
        inp(0.8, 0.3),
        inp(0.6, 0.9),  # grasped, user idle -> Auto
        inp(0.3, 1.0, vla_grip_intent=1.0),  # (iii) transport, the VLA keeps holding
        inp(0.2, 1.0),
        inp(0.4, 1.0, vla_grip_intent=1.0),
        inp(0.7, 1.0, vla_grip_intent=1.0),  # above the cup: proximity, no release intent yet
        inp(0.8, 1.0, vla_grip_intent=0.0),  # (iv) the VLA prepares to open -> Assist
        inp(0.8, 1.0, user_command=U),  # user aligns the pen over the cup
        inp(0.8, 1.0, user_command=U),
        inp(0.8, 1.0, user_gripper=RELEASE),  # manual release
        inp(0.8, 0.6),  # opening; |Δ| = 0.6 > eps
        inp(0.7, 0.2),  # open: |Δ| <= eps -> Auto
        inp(0.2, 0.0, vla_grip_intent=0.0),
    ]
    ds = run(arb, script)
    ms = modes(ds)
    assert ms == [A, A, V, V, V, V, A, A, A, A, A, V, V, V, V, V, A, A]
    assert segments(ms) == [A, V, A, V, A]
    assert ds[2].i_ia and ds[11].i_ia and not ds[11].i_user
    # no premature drop: the gripper stays commanded closed until the user presses B
    grip = [d.gripper_command for d in ds]
    assert grip[4:14] == [1.0] * 10
    assert grip[14:] == [0.0] * 4


# ------------------------------------------------------------------ manual override, policy


def test_manual_override_at_any_time():
    arb = Arbiter(ALG1)
    ds = run(
        arb,
        [
            inp(0.0, 0.0),
            inp(0.0, 0.0, user_command=U),  # joystick far from any object
            inp(0.0, 0.0),
            inp(0.0, 0.0, user_gripper=GRASP),  # button alone is user activity
            inp(0.0, 0.3),
        ],
    )
    assert modes(ds) == [A, V, A, V, A]
    assert ds[1].i_user and not ds[1].i_ia and "user active" in ds[1].reason
    assert ds[4].gripper_command == 1.0  # the manual grasp keeps closing in Auto


def test_literal_hold_state_follows_q_grip():
    """gripper_hold='state' is Algorithm 1's literal ã_grip <- q_grip."""
    arb = Arbiter(
        ArbitrationConfig(gripper_hold="state", assist_hold_steps=0, handover_cooldown_steps=0)
    )
    ds = run(arb, [inp(0.0, 0.0, user_gripper=GRASP), inp(0.0, 0.3)])
    assert ds[0].gripper_command == 1.0
    assert ds[1].gripper_command == 0.3  # stops the closing: why it is not the default


def test_cache_frozen_outside_auto_and_manual_grasp_consequence():
    """Cache refresh only in AUTO: a grasp the VLA did not intend keeps |Δ| > eps, so the system
    stays in Assist (user idle) while p_it > tau, and leaves once p_it drops."""
    arb = Arbiter(ALG1)
    ds = run(
        arb,
        [
            inp(0.8, 0.0, vla_grip_intent=0.0),
            inp(0.8, 0.0, user_gripper=GRASP),  # manual grasp, VLA intent 0
            inp(0.8, 1.0, vla_grip_intent=1.0),  # chunk arrives during Assist: ignored
            inp(0.8, 1.0),
            inp(0.4, 1.0),  # p_it drops -> Auto
            inp(0.4, 1.0, vla_grip_intent=1.0),  # now refreshed
        ],
    )
    assert modes(ds) == [A, V, V, V, A, A]
    assert ds[2].i_ia and not ds[2].i_user and ds[2].cached_grip == 0.0
    assert ds[5].cached_grip == 1.0 and ds[5].delta_grip == 0.0


def test_new_intent_takes_effect_on_the_step_it_arrives():
    arb = Arbiter(ALG1)
    d = arb.step(inp(0.9, 0.0, vla_grip_intent=0.9))
    assert d.mode is V and d.delta_grip == pytest.approx(0.9)


# ------------------------------------------------------------------ voice and stop


def test_voice_holds_then_swaps_prompt():
    arb = Arbiter(ALG1, prompt="open the drawer")
    ds = run(
        arb,
        [
            inp(0.1, 0.0),
            inp(0.9, 0.0, talk_button=True, user_command=U, vla_grip_intent=0.0),
            inp(0.9, 0.0, talk_button=True),
            inp(0.9, 0.0),  # released, transcription pending: keep holding
            inp(0.9, 0.0, transcript="  put the grape in the drawer "),
            inp(0.2, 0.0),
        ],
    )
    assert modes(ds) == [A, S, S, S, A, A]
    for d in ds[1:4]:
        assert d.hold and not d.query_vla and not d.use_shared
        assert d.prompt == "open the drawer"
    assert ds[1].record_audio and ds[2].record_audio and not ds[3].record_audio
    assert ds[4].prompt == "put the grape in the drawer" and ds[4].prompt_changed
    assert not ds[5].prompt_changed and ds[5].prompt == "put the grape in the drawer"


def test_voice_timeout_and_empty_transcript_keep_prompt():
    arb = Arbiter(
        ArbitrationConfig(voice_timeout_steps=2, assist_hold_steps=0, handover_cooldown_steps=0),
        prompt="p1",
    )
    ds = run(arb, [inp(0, 0, talk_button=True), inp(0, 0), inp(0, 0), inp(0, 0)])
    assert modes(ds) == [S, S, S, A]
    assert "timed out" in ds[3].reason and ds[3].prompt == "p1"
    ds = run(arb, [inp(0, 0, talk_button=True), inp(0, 0, transcript="   ")])
    assert ds[1].prompt == "p1" and not ds[1].prompt_changed and "empty" in ds[1].reason


def test_voice_then_assist_when_user_moves():
    arb = Arbiter(ALG1)
    ds = run(arb, [inp(0, 0, talk_button=True), inp(0, 0, transcript="go", user_command=U)])
    assert modes(ds) == [S, V] and ds[1].prompt == "go"


def test_stop_latches_until_reset():
    arb = Arbiter(ALG1)
    ds = run(
        arb,
        [
            inp(0.1, 0.0),
            inp(0.1, 0.0, estop=True),
            inp(0.1, 0.0),
            inp(0.9, 0.0, user_command=U, talk_button=True),
            inp(0.9, 0.0, user_gripper=GRASP),
        ],
    )
    assert modes(ds) == [A, X, X, X, X]
    assert all(d.hold and not d.query_vla and not d.use_shared for d in ds[1:])
    assert all(d.gripper_command == 0.0 for d in ds)  # gripper held, button ignored
    assert arb.estopped
    arb.reset()
    assert not arb.estopped
    d = arb.step(inp(0.9, 0.0, vla_grip_intent=1.0))  # a chunk from before the stop
    assert d.mode is A and d.cached_grip == 0.0 and "ignored" in d.reason
    d = arb.step(inp(0.9, 0.0, vla_grip_intent=1.0))  # queried after the reset
    assert d.mode is V and d.cached_grip == 1.0


# ------------------------------------------------------------------ logging, validation


def test_decision_to_dict_is_json_serialisable():
    arb = Arbiter(ALG1, prompt="p")
    d = arb.step(inp(0.9, 0.0, vla_grip_intent=1.0))
    row = json.loads(json.dumps(d.to_dict()))
    assert row["mode"] == "assist" and row["i_ia"] is True and row["cached_grip"] == 1.0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"p_it": float("nan"), "q_grip": 0.0}, "p_it"),
        ({"p_it": 1.5, "q_grip": 0.0}, "p_it"),
        ({"p_it": 0.1, "q_grip": float("inf")}, "q_grip"),
        ({"p_it": 0.1, "q_grip": 0.0, "user_command": np.array([np.nan])}, "user_command"),
        ({"p_it": 0.1, "q_grip": 0.0, "user_command": np.zeros((2, 3))}, "user_command"),
        ({"p_it": 0.1, "q_grip": 0.0, "user_command": np.array(["a"])}, "user_command"),
        ({"p_it": 0.1, "q_grip": 0.0, "user_gripper": 0.5}, "user_gripper"),
        ({"p_it": 0.1, "q_grip": 0.0, "vla_grip_intent": float("nan")}, "vla_grip_intent"),
        ({"p_it": "0.1", "q_grip": 0.0}, "p_it"),
    ],
)
def test_malformed_inputs_raise_value_error_naming_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ArbitrationInputs(**kwargs)


def test_config_validation():
    with pytest.raises(ValueError, match="eps"):
        ArbitrationConfig(eps=1.5)
    with pytest.raises(ValueError, match="gripper_hold"):
        ArbitrationConfig(gripper_hold="vla")  # type: ignore[arg-type]


# ------------------------------------------------------------------ property


step_st = st.builds(
    ArbitrationInputs,
    p_it=st.floats(0, 1),
    q_grip=st.floats(0, 1),
    user_command=st.sampled_from([None, np.zeros(6), U]),
    user_gripper=st.sampled_from([None, None, None, 0.0, 1.0]),
    talk_button=st.booleans(),
    estop=st.sampled_from([False] * 15 + [True]),
    vla_grip_intent=st.one_of(st.none(), st.floats(0, 1)),
    transcript=st.sampled_from([None, None, "new prompt"]),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(step_st, min_size=1, max_size=40))
def test_property_mode_follows_indicator(seq):
    arb = Arbiter(ALG1)
    stopped = False
    prev = None
    for s in seq:
        d = arb.step(s)
        stopped = stopped or s.estop
        assert sum([d.query_vla, d.use_shared, d.hold]) == 1
        assert 0.0 <= d.gripper_command <= 1.0
        if stopped:
            assert d.mode is X
        elif d.mode in (A, V):
            # Outside VOICE/STOP the mode is exactly pi_sys's indicator (Eq. assistron).
            assert (d.mode is V) == d.i_int
            expected = intervention_indicator(
                s.p_it, d.cached_grip, s.q_grip, user_is_active(s.user_command, s.user_gripper)
            )
            assert (d.i_ia, d.i_user, d.i_int) == expected
        if s.talk_button and not stopped:
            assert d.mode is S
        if d.mode is V and s.user_gripper is not None:
            assert d.gripper_command == s.user_gripper  # the user owns the gripper in Assist
        elif prev is not None:
            assert d.gripper_command == prev  # otherwise held: the VLA never actuates it
        prev = d.gripper_command


def test_assist_hold_keeps_assist_after_the_user_lets_go():
    """The authors' 1 s hold: ASSIST -> AUTO only after the user idled for the hold time."""
    arb = Arbiter(ArbitrationConfig(assist_hold_steps=3, handover_cooldown_steps=0))
    u = np.array([0.1, 0, 0, 0, 0, 0, 0.0])
    assert arb.step(inp(0.1, 0.0, user_command=u)).mode is Mode.ASSIST
    modes = [arb.step(inp(0.1, 0.0)).mode for _ in range(5)]
    assert modes == [Mode.ASSIST, Mode.ASSIST, Mode.ASSIST, Mode.AUTO, Mode.AUTO]
    assert Arbiter(ALG1).step(inp(0.1, 0.0)).mode is Mode.AUTO  # no timers: Algorithm 1


def test_the_default_timers_are_the_authors_1_s_hold_and_2_s_cooldown_at_15_hz():
    cfg = ArbitrationConfig()
    assert (cfg.assist_hold_steps, cfg.handover_cooldown_steps) == (15, 30)
    assert (ASSIST_HOLD_S, HANDOVER_COOLDOWN_S) == (1.0, 2.0)


def test_handover_cooldown_blocks_an_automatic_handover_right_after_returning():
    """The authors' 2 s cooldown: no I_ia handover for a while after ASSIST -> AUTO."""
    arb = Arbiter(ArbitrationConfig(assist_hold_steps=0, handover_cooldown_steps=2))
    u = np.array([0.1, 0, 0, 0, 0, 0, 0.0])
    arb.step(inp(0.1, 0.0, vla_grip_intent=1.0))  # AUTO, cache the VLA's wish to close
    arb.step(inp(0.1, 0.0, user_command=u))  # the user drives: ASSIST
    assert arb.step(inp(0.1, 0.0)).mode is Mode.AUTO  # lets go (p_it low): AUTO
    modes = [arb.step(inp(0.9, 0.0)).mode for _ in range(4)]  # now p_it is high
    assert modes == [Mode.AUTO, Mode.AUTO, Mode.ASSIST, Mode.ASSIST]
    with pytest.raises(ValueError, match="handover_cooldown_steps must be >= 0"):
        ArbitrationConfig(handover_cooldown_steps=-1)


def test_the_detector_matters_only_when_the_gripper_disagrees_and_nothing_else_decides():
    from assistron.control.arbitration import detector_can_matter

    assert detector_can_matter(1.0, 0.0, user_decides=False)  # the VLA wants to close
    assert detector_can_matter(0.0, 1.0, user_decides=False)  # ... or to open
    assert not detector_can_matter(1.0, 1.0, user_decides=False)  # cache agrees with the hand
    assert not detector_can_matter(1.0, 0.0, user_decides=True)  # the person decides anyway
    assert not detector_can_matter(0.6, 0.0, user_decides=False, eps=0.7)  # within eps
