"""Each part of the simulated user on its own: humanizer, gamepad encoder, drive policy, intent.

These are the behaviour rules that decide every experimental result; each is a pure function
(or a small state machine) tested here without running an episode.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from assistron.core.interfaces import Mode
from assistron.teleop.mapping import DEFAULT_MAP, twist_from_axes
from assistron.users import drive as D
from assistron.users import gamepad as G
from assistron.users import humanizer as H

# ----------------------------------------------------------------------------- humanizer


def test_push_through_ramps_the_floor_to_full_deflection_over_the_push_ramp():
    twist = np.array([0.01, 0, 0, 0, 0, 0.01])
    assert np.array_equal(H.push_through(twist, 0.2, 1.0, 0.0), twist)  # robot follows
    half = H.push_through(twist, 0.2, 1.0, H.PUSH_RAMP_S / 2)
    assert math.isclose(np.linalg.norm(half[:3]), 0.5 * 0.2)
    assert math.isclose(np.linalg.norm(half[3:]), 0.5 * 1.0)  # rotation too
    full = H.push_through(twist, 0.2, 1.0, 10 * H.PUSH_RAMP_S)
    assert math.isclose(np.linalg.norm(full[:3]), 0.2) and full[1] == 0  # full, same direction
    fast = np.array([0.3, 0, 0, 0, 0, 0.0])
    assert np.array_equal(H.push_through(fast, 0.2, 1.0, 10.0), fast)  # never slows down


def test_the_deflection_a_person_dares_rises_to_full_when_the_arm_does_not_follow():
    assert H.push_fraction(0.25, 0.0) == 0.25  # the arm follows: the usual stick
    assert H.push_fraction(0.25, H.PUSH_RAMP_S / 2) == pytest.approx(0.625)
    assert H.push_fraction(0.25, 10 * H.PUSH_RAMP_S) == 1.0
    assert H.push_fraction(0.25, -1.0) == 0.25
    enc = G.GamepadEncoder(DEFAULT_MAP, speed_fraction=0.25, both_sticks=True)
    want = np.array([1.0, 0, 0, 0, 0, 0])  # far more than the pad gives
    usual = enc.encode(want, None, talk=False).twist[0]
    pushed = enc.encode(want, None, talk=False, dare=1.0).twist[0]
    assert usual == pytest.approx(0.25 * DEFAULT_MAP.max_linear_speed, rel=1e-3)
    assert pushed == pytest.approx(DEFAULT_MAP.max_linear_speed, rel=1e-3)


def test_heading_noise_is_a_persistent_rotation():
    h = H.next_heading(np.zeros(3), np.array([1.0, 0, 0]))
    assert np.allclose(h, [0.05, 0, 0])
    assert np.allclose(H.next_heading(h, np.zeros(3)), [0.0475, 0, 0])
    rot = H.heading_rotation(np.array([0, 0, math.pi / 2]))
    assert np.allclose(rot @ [1, 0, 0], [0, 1, 0])
    assert np.array_equal(H.heading_rotation(np.zeros(3)), np.eye(3))
    tw = H.rotate_twist(rot, np.array([1.0, 0, 0, 1.0, 0, 0]), gain=0.5)
    assert np.allclose(tw, [0, 0.5, 0, 0, 0.5, 0])


def test_reaction_delay_and_lag():
    assert H.lag_alpha(1 / 15, 0.0) == 1.0
    assert math.isclose(H.lag_alpha(1 / 15, 0.25), 1 - math.exp(-(1 / 15) / 0.25))
    hz = H.Humanizer(3, 0.0, 0.0, 1.0, 1 / 15, np.random.default_rng(0))
    intents = [np.array([0.1 * k, 0, 0, 0, 0, 0.0]) for k in range(8)]
    out = [hz.step(x)[0] for x in intents]
    # the stick plays the intent of 3 ticks earlier (the line starts with the first intent)
    assert np.allclose(out, [0.1 * max(0, k - 3) for k in range(8)])


# ------------------------------------------------------------------------ gamepad encoder


def test_deflection_caps_at_the_users_speed_fraction():
    assert np.allclose(G.deflection(np.array([0.1, 0, 0]), 0.2, 0.8), [0.5, 0, 0])
    assert np.allclose(G.deflection(np.array([1.0, 0, 0]), 0.2, 0.8), [0.8, 0, 0])


def test_one_stick_keeps_the_larger_motion():
    v, w = np.array([0.5, 0, 0]), np.array([0, 0.2, 0])
    assert np.array_equal(G.one_stick(v, w)[1], np.zeros(3))
    assert np.array_equal(G.one_stick(0.1 * v, w)[0], np.zeros(3))


def test_bumper_taps_average_to_the_wanted_speed():
    acc, presses = 0.0, 0
    for _ in range(100):
        down, acc = G.tap(acc, 0.3)
        presses += down
    assert presses in (29, 30, 31)  # sigma-delta: 30% of the ticks at full speed
    assert G.tap(0.4, 0.0) == (False, 0.0)  # not wanting up resets the accumulator


def test_deadzones_are_pushed_past_so_the_pad_reports_the_wanted_deflection():
    x, y = G.past_deadzone(0.3, 0.0, 0.2)
    assert math.isclose(x, 0.2 + 0.3 * 0.8) and y == 0.0
    assert G.past_deadzone(0.0, 0.0, 0.2) == (0.0, 0.0)
    assert G.past_trigger_deadzone(0.0, 0.1) == 0.0
    assert math.isclose(G.past_trigger_deadzone(0.5, 0.1), 0.1 + 0.5 * 0.9)


def test_encoder_output_is_what_the_pad_map_reads_back():
    enc = G.GamepadEncoder(DEFAULT_MAP, speed_fraction=1.0, both_sticks=True)
    want = np.array([0.5, -0.3, 0.0, 0, 0, 0]) * DEFAULT_MAP.max_linear_speed
    out = enc.encode(want, "a", talk=False)
    assert np.allclose(out.twist[:2], want[:2], atol=1e-6) and out.gripper == 1.0
    talk = enc.encode(np.zeros(6), None, talk=True)
    assert talk.talk and not np.any(talk.twist)
    assert twist_from_axes((0.0,) * 6, (0,) * 11, DEFAULT_MAP)[1] is None  # idle pad


# ---------------------------------------------------------------------------- drive policy


def test_stuck_time_grows_while_the_robot_lags_and_decays_twice_as_fast():
    cmd, dt = np.array([0.1, 0, 0, 0, 0, 0]), 0.1
    s = D.stuck_time(0.0, cmd, np.array([0.01, 0, 0]), dt)
    assert math.isclose(s, 0.1)
    assert math.isclose(D.stuck_time(s, cmd, np.array([0.09, 0, 0]), dt), 0.0)
    assert D.stuck_time(0.5, np.zeros(6), np.zeros(3), dt) == pytest.approx(0.3)  # no command


def test_robot_wrong_is_judged_only_while_the_robot_drives_itself():
    want, still = np.array([0.1, 0, 0, 0, 0, 0]), np.zeros(3)
    assert D.robot_wrong(want, still, Mode.AUTO)  # AUTO standing still: wrong
    assert D.robot_wrong(want, still, None)  # no mode shown: judged as before
    assert not D.robot_wrong(want, still, Mode.ASSIST)  # the hold after letting go: no fault
    assert not D.robot_wrong(want, np.array([0, 0.1, 0]), Mode.ASSIST)
    assert not D.robot_wrong(want, np.array([0.08, 0, 0]), Mode.AUTO)  # AUTO going right


def test_moving_wrong_judges_direction_and_speed():
    want = np.array([0.1, 0, 0, 0, 0, 0])
    assert not D.moving_wrong(want, np.array([0.08, 0.01, 0]))
    assert D.moving_wrong(want, np.array([0.0, 0.1, 0]))  # sideways
    assert D.moving_wrong(want, np.array([0.01, 0, 0]))  # far too slow
    assert not D.moving_wrong(np.zeros(6), np.array([0, 0.3, 0]))  # nothing to judge


def test_patience_needs_an_unbroken_stretch():
    over, since = D.patience_over(True, None, 1.0, 2.0)
    assert (over, since) == (False, 1.0)
    assert D.patience_over(True, since, 3.0, 2.0) == (True, 1.0)
    assert D.patience_over(False, since, 3.0, 2.0) == (False, None)


def test_handover_starts_when_assist_comes_while_idle_and_ends_with_the_mode():
    assert D.in_handover(False, Mode.ASSIST, drove_last=False)
    assert not D.in_handover(False, Mode.ASSIST, drove_last=True)  # the user caused ASSIST
    assert D.in_handover(True, "assist", drove_last=True)  # keeps going
    assert not D.in_handover(True, Mode.AUTO, drove_last=True)


def test_assist_that_goes_on_after_the_user_let_go_is_no_handover():
    # the system switched AUTO -> ASSIST while the person was idle: a handover
    assert D.in_handover(False, Mode.ASSIST, drove_last=False, before=Mode.AUTO)
    assert D.in_handover(False, Mode.ASSIST, drove_last=False, before=Mode.VOICE)
    # ASSIST held on after the person's own input (the ASSIST hold): not a handover
    assert not D.in_handover(False, Mode.ASSIST, drove_last=False, before=Mode.ASSIST)
    # a handover in progress survives a pause of the person
    assert D.in_handover(True, Mode.ASSIST, drove_last=False, before=Mode.ASSIST)
    assert not D.in_handover(True, Mode.AUTO, drove_last=False, before=Mode.ASSIST)


def test_giving_up_and_prompting():
    assert D.gives_up(130.0, 120.0, 0, 2, can_drive=True)
    assert D.gives_up(10.0, 120.0, 3, 2, can_drive=True)
    assert not D.gives_up(10.0, 120.0, 3, 2, can_drive=False)  # voice only: no retries
    assert D.prompt_due(0, 1, 0.0, 40.0, repeats=False)  # a new sub-task
    assert not D.prompt_due(1, 1, 50.0, 40.0, repeats=False)
    assert D.prompt_due(1, 1, 50.0, 40.0, repeats=True)  # voice-only users say it again


def test_gripper_press_waits_for_the_reaction_delay_and_holds():
    press = D.schedule_press(None, 1.0, now=1.0, delay_s=0.4)
    assert press == D.ButtonPress(1.4, "a")
    assert D.schedule_press(press, None, 2.0, 0.4) is press
    assert D.press_state(press, 1.2, holds=True) == (None, False)
    assert D.press_state(press, 1.5, holds=True) == ("a", False)
    assert D.press_state(press, 1.4 + D.GRIP_PRESS_S + 0.01, holds=True) == (None, True)
    assert D.press_state(press, 1.5, holds=False) == (None, True)  # no buttons: lapses


def test_takes_over_for_any_reason():
    assert not D.takes_over(False, False, 5.0, 4.0, False)
    assert D.takes_over(True, False, 5.0, 4.0, False)
    assert D.takes_over(False, True, 5.0, 4.0, False)
    assert D.takes_over(False, False, 5.0, 6.0, False)  # intervention still running
    assert D.takes_over(False, False, 5.0, 4.0, True)  # pressing a button


# ---------------------------------------------------------------------------------- intent


def test_intent_follows_the_expert_plan_and_restarts_it(blind_env_users):
    from assistron.core.kinematics import joint_dofs
    from assistron.sim import scene as S
    from assistron.users.intent import ExpertIntent, person_expert_config

    env = blind_env_users
    env.reset(seed=0)
    m = env.model
    intent = ExpertIntent(
        env, person_expert_config(0.4, 0.25), m.site(S.TCP_SITE).id, joint_dofs(m, S.ARM_JOINTS)
    )
    intent.start("open_drawer")
    first = intent.next(0.0)
    assert first.phase == "approach" and np.linalg.norm(first.twist[:3]) > 0
    intent.start(None)
    assert intent.next(0.7).phase == "done" and intent.next(0.7).gripper == 0.7


def test_person_config_keeps_the_delayed_servo_stable():
    from assistron.users.intent import person_expert_config

    slow = person_expert_config(0.9, 0.6)
    assert slow.pos_gain * (0.9 + 0.6) == pytest.approx(0.8)
    assert person_expert_config(0.0, 0.0).pos_gain == 4.0  # capped


def test_a_person_gives_up_on_a_way_point_after_the_phase_timeout():
    from assistron.users.intent import PHASE_TIMEOUT_S, person_expert_config

    assert person_expert_config(0.4, 0.25).phase_timeout == round(PHASE_TIMEOUT_S * 15)
    assert person_expert_config(0.4, 0.25, control_hz=30).phase_timeout == 2 * 15 * 30


def test_a_retreat_is_done_once_the_hand_is_clear_of_where_it_let_go():
    from assistron.users.intent import retreat_passed

    let_go, waypoint = np.zeros(3), np.array([-0.04, 0.0, 0.12])
    assert not retreat_passed(let_go, let_go, waypoint, 0.015)  # still at the handle
    assert not retreat_passed(np.array([0, 0, 0.06]), let_go, waypoint, 0.015)  # half-way
    assert retreat_passed(np.array([-0.03, 0, 0.11]), let_go, waypoint, 0.015)  # there
    # someone else took the hand 25 cm away sideways: nothing to back away from any more
    assert retreat_passed(np.array([0.2, -0.15, 0.0]), let_go, waypoint, 0.015)
    assert not retreat_passed(np.array([0.2, -0.15, 0.0]), None, waypoint, 0.015)


def _person_intent(env, subtask):
    from assistron.core.kinematics import joint_dofs
    from assistron.sim import scene as S
    from assistron.users.intent import ExpertIntent, person_expert_config

    m = env.model
    site, dofs = m.site(S.TCP_SITE).id, joint_dofs(m, S.ARM_JOINTS)
    intent = ExpertIntent(env, person_expert_config(0.25, 0.12), site, dofs)
    intent.start(subtask)
    return intent, site, dofs


def _drive_until(env, intent, site, dofs, phase: str, grip: float = 0.0, limit: int = 3000):
    """Step the env with the person's own intent (a perfect stick) until ``phase`` starts."""
    from assistron.core.kinematics import dls, site_jacobian

    for _ in range(limit):
        it = intent.next(grip)
        grip = it.gripper
        if it.phase == phase:
            return grip
        jac = site_jacobian(env.model, env.data, site, dofs)
        env.step(np.concatenate([dls(jac, it.twist, 0.05**2), [grip]]))
    raise AssertionError(f"the plan never reached {phase!r}")


def test_a_hand_moved_away_after_the_release_is_not_brought_back(blind_env_users):
    from assistron.core.kinematics import dls, site_jacobian

    env = blind_env_users
    env.reset(seed=0)  # the drawer starts shut: the grape plan opens it first
    intent, site, dofs = _person_intent(env, "grape_in_drawer")
    _drive_until(env, intent, site, dofs, "retreat")
    m, d = env.model, env.data
    goal = d.xpos[m.body("grape").id] + np.array([0.0, 0.0, 0.2])
    for _ in range(60):  # someone else (AUTO) takes the hand toward the grape
        v = np.clip(3 * (goal - d.site_xpos[site]), -0.2, 0.2)
        jac = site_jacobian(m, d, site, dofs)
        env.step(np.concatenate([dls(jac, np.r_[v, 0, 0, 0], 0.05**2), [0.0]]))
    assert intent.next(0.0).phase == "approach"  # on to the grape from where the hand is


def test_a_retreat_the_robot_does_not_follow_ends_at_the_phase_timeout(blind_env_users):
    from assistron.users.intent import PHASE_TIMEOUT_S

    env = blind_env_users
    env.reset(seed=0)
    intent, site, dofs = _person_intent(env, "grape_in_drawer")
    _drive_until(env, intent, site, dofs, "retreat")
    phases = [intent.next(0.0).phase for _ in range(round(PHASE_TIMEOUT_S * 15) + 5)]
    assert phases.count("retreat") == round(PHASE_TIMEOUT_S * 15) - 1  # the arm held still
    assert phases[-1] == "approach"


@pytest.fixture(scope="module")
def blind_env_users():
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield env
    env.close()


def test_descent_lines_up_before_the_last_centimetres():
    from assistron.users.intent import DESCEND_CLEARANCE_M, descend_like_a_person

    goal = np.zeros(3)
    down = np.array([0.0, 0.0, -0.05, 0, 0, 0])
    high = np.array([0.05, 0.0, DESCEND_CLEARANCE_M + 0.01])
    assert np.array_equal(descend_like_a_person(down, high, goal), down)  # still high: descend
    lined_up = np.array([0.005, 0.0, 0.02])
    assert np.array_equal(descend_like_a_person(down, lined_up, goal), down)
    off = descend_like_a_person(down, np.array([0.03, 0.0, 0.03]), goal)
    assert off[2] == 0.0  # off to the side, not low yet: stop going down
    low = descend_like_a_person(down, np.array([0.03, 0.0, 0.01]), goal)
    assert low[2] == pytest.approx(0.03)  # off to the side and low: back up a little


def test_a_robot_driving_away_from_the_goal_goes_astray():
    window = 45
    closing = [0.30 - 0.002 * i for i in range(60)]
    assert not D.goes_astray(closing, window)
    away = [0.10 + 0.002 * i for i in range(60)]  # 9 cm farther over 3 s
    assert D.goes_astray(away, window)
    assert not D.goes_astray(away[:10], window)  # not watched long enough yet
    # a shared-autonomy user re-prompts when astray, after the cool-off only
    assert D.prompt_due(1, 1, D.REPROMPT_COOLOFF_S + 0.1, D.REPROMPT_COOLOFF_S, repeats=True)
    assert not D.prompt_due(1, 1, 1.0, D.REPROMPT_COOLOFF_S, repeats=True)


def test_a_person_redoes_what_they_finished_and_someone_undid():
    order = ("open_drawer", "grape_in_drawer", "avocado_in_box")
    holds = {"open_drawer": True, "grape_in_drawer": True}
    assert D.next_subtask(order, 2, {"open_drawer", "grape_in_drawer"}, holds) == 2
    shut = holds | {"open_drawer": False}  # the drawer was pushed shut
    assert D.next_subtask(order, 2, {"open_drawer", "grape_in_drawer"}, shut) == 0
    assert D.next_subtask(order, 2, {"grape_in_drawer"}, shut) == 2  # given up: not redone
    assert D.next_subtask(order, 3, set(), {}) == 3  # nothing left


def test_a_drawer_pushed_shut_after_it_was_opened_is_opened_again(blind_env_users):
    import mujoco

    from assistron.sim import objects
    from assistron.sim.randomization import yaw_quat
    from assistron.users.profiles import profile
    from assistron.users.simulated import SimulatedUser

    env = blind_env_users
    env.reset(seed=0)
    m, d = env.model, env.data
    drawer = m.jnt_qposadr[m.joint(objects.DRAWER_JOINT).id]
    d.qpos[drawer] = 0.15
    mujoco.mj_forward(m, d)
    order = ("open_drawer", "avocado_in_box")
    user = SimulatedUser(env, profile("expert"), method="direct", subtasks=order)
    obs = env._obs()
    user.read(obs, 0.0)
    assert user.subtask == "avocado_in_box"  # the drawer was open: on to the avocado
    d.qpos[drawer] = 0.0  # someone else pushes it shut ...
    a = env._free_qadr["avocado"]  # ... and the avocado goes in the box
    box = d.xpos[m.body("box").id]
    d.qpos[a : a + 3], d.qpos[a + 3 : a + 7] = box + np.array([0, 0, 0.04]), yaw_quat(0.0)
    mujoco.mj_forward(m, d)
    user.read(obs, 1 / 15)
    assert user.subtask == "open_drawer"  # the person re-checks and opens it again
    d.qpos[drawer] = 0.15
    mujoco.mj_forward(m, d)
    user.read(obs, 2 / 15)
    assert user.subtask is None  # everything holds: done


def test_the_person_aims_at_the_drawer_while_the_grape_plan_opens_it(blind_env_users):
    import mujoco

    from assistron.sim import objects, tasks
    from assistron.users.profiles import profile
    from assistron.users.simulated import SimulatedUser

    env = blind_env_users
    m, d = env.model, env.data
    for opening, aim in ((0.0, "drawer"), (tasks.DRAWER_PULL_M, "grape")):
        env.reset(seed=0)
        d.qpos[m.jnt_qposadr[m.joint(objects.DRAWER_JOINT).id]] = opening
        mujoco.mj_forward(m, d)
        user = SimulatedUser(env, profile("expert"), method="direct", subtasks=("grape_in_drawer",))
        assert user.aim == "grape"  # before the plan ran: the sub-task's object
        user.read(env._obs(), 0.0)
        assert user.aim == aim


def test_a_contact_approach_stalled_near_the_goal_is_over():
    from assistron.users.intent import STALL_NEAR_M, STALL_PROGRESS_M, stalled_near

    window = 31  # 2 s at 15 Hz
    stuck = [0.02] * window  # 2 cm short, not getting closer
    assert stalled_near(stuck, window)
    assert not stalled_near(stuck[:-1], window)  # not watched for 2 s yet
    closing = [0.03 - 0.0005 * i for i in range(window)]  # 15 mm closer in 2 s
    assert not stalled_near(closing, window)
    creeping = [0.025 - (STALL_PROGRESS_M * 0.9) * i / (window - 1) for i in range(window)]
    assert stalled_near(creeping, window)  # under 5 mm in 2 s: as good as stalled
    far = [STALL_NEAR_M + 0.01] * window  # stalled, but not near: keep at it
    assert not stalled_near(far, window)


def test_a_descent_stalled_two_centimetres_short_tries_the_grasp(blind_env_users):
    from assistron.core.kinematics import dls, site_jacobian
    from assistron.users.intent import STALL_S

    env = blind_env_users
    env.reset(seed=0)
    intent, site, dofs = _person_intent(env, "avocado_in_box")
    _drive_until(env, intent, site, dofs, "descend")
    m, d = env.model, env.data
    for _ in range(600):  # descend until 2 cm short of the grasp point
        it = intent.next(0.0)
        goal = intent._expert.descent_goal
        if goal is not None and np.linalg.norm(d.site_xpos[site] - goal) < 0.02:
            break
        jac = site_jacobian(m, d, site, dofs)
        env.step(np.concatenate([dls(jac, it.twist, 0.05**2), [0.0]]))
    assert it.phase == "descend"
    phases = [intent.next(0.0).phase for _ in range(round(STALL_S * 15) + 2)]  # the arm stalls
    assert phases[0] == "descend" and phases[-1] == "grasp"  # not a 1.2 cm arrival: a try


def test_failures_count_failed_attempts_and_abandoned_way_points(blind_env_users):
    from assistron.users.intent import PHASE_TIMEOUT_S

    env = blind_env_users
    env.reset(seed=0)
    intent, *_ = _person_intent(env, "avocado_in_box")
    assert intent.failures == 0
    for _ in range(round(PHASE_TIMEOUT_S * 15) + 1):  # the arm never moves: approach given up
        intent.next(0.0)
    assert intent.failures == 1 and intent.retries == 0
    intent.retries += 1  # as a plan that ran out: another attempt of the same sub-task
    intent.start("avocado_in_box", reset_retries=False)
    assert intent.failures == 2  # the earlier attempt's abandoned way-point still counts
    intent.start("avocado_in_box")  # a new visit: from nothing
    assert intent.failures == 0


def test_after_repeated_failures_a_person_re_prompts_then_takes_over():
    assert not D.reprompt_after_failure(0, 0, every=False)
    assert D.reprompt_after_failure(1, 0, every=False)  # the first failure: say it again
    assert not D.reprompt_after_failure(1, 1, every=False)  # already said since
    assert not D.reprompt_after_failure(2, 1, every=False)  # the second: take over instead
    assert D.reprompt_after_failure(2, 1, every=True)  # voice only: each failure
    assert not D.takes_over_for_good(1) and D.takes_over_for_good(2)
    assert D.takes_over(False, False, 5.0, 4.0, False, for_good=True)


def test_a_shared_autonomy_user_re_prompts_then_drives_for_good(blind_env_users):
    from assistron.users.intent import PHASE_TIMEOUT_S
    from assistron.users.profiles import profile
    from assistron.users.simulated import SimulatedUser

    env = blind_env_users
    env.reset(seed=0)
    patient = replace(profile("expert"), patience_s=1e6)  # never takes over a wrong robot
    user = SimulatedUser(env, patient, method="assistron", subtasks=("avocado_in_box",))
    obs, hz = env._obs(), 15
    timeout = round(PHASE_TIMEOUT_S * hz)
    # the arm never moves (AUTO holds it): every way-point of the plan is given up in turn
    inputs = [user.read(obs, k / hz, Mode.AUTO) for k in range(3 * timeout)]
    talk = [u.talk for u in inputs]
    assert talk[0] and not any(talk[hz * 3 : timeout])  # the first prompt, then silence
    assert any(talk[timeout : timeout + 3 * hz])  # the first failure: said again at once
    drove = [bool(np.any(u.twist)) or u.gripper is not None for u in inputs]
    assert not any(drove[: 2 * timeout])  # waiting for the robot
    assert all(drove[2 * timeout + hz :])  # the second failure (then a press): drives on


def test_a_person_lets_go_and_backs_away_before_moving_on():
    assert D.finishing_in_hand(1.0, False, "pull")  # the drawer is open, the handle in hand
    assert D.finishing_in_hand(0.0, True, "release")  # pressing B
    assert D.finishing_in_hand(0.0, False, "retreat")  # backing away
    assert not D.finishing_in_hand(0.0, False, "done")
    assert not D.finishing_in_hand(0.0, False, "approach")  # the plan's next attempt began


def test_the_drawer_stays_open_when_the_person_moves_on_to_the_grape():
    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, run_episode
    from assistron.sim import tasks
    from assistron.users.profiles import profile

    seen: dict[str, float] = {}

    def watch(env, user, loop, t):
        if user.subtask == "grape_in_drawer":
            opening = tasks.drawer_opening(env.model, env.data)
            seen.setdefault("at_switch", opening)
            seen["least"] = min(seen.get("least", 1.0), opening)
            seen.setdefault("grip", float(env.data.ctrl[7]))

    spec = EpisodeSpec(
        "direct", profile("expert"), 0, ("open_drawer", "grape_in_drawer"), time_limit_s=25
    )
    run_episode(spec, Models(), observer=watch)
    assert seen["grip"] < 0.5  # the handle was let go before the grape's plan began
    assert seen["at_switch"] >= tasks.DRAWER_PULL_M - 0.02  # the pull was finished
    assert seen["least"] >= tasks.DRAWER_OPEN_M  # and nobody dragged the drawer shut


def test_a_person_plans_before_each_new_subtask():
    assert D.deliberating(now=2.0, task_start=0.0, plan_s=5.0)
    assert not D.deliberating(now=5.0, task_start=0.0, plan_s=5.0)
    assert not D.deliberating(now=2.0, task_start=None, plan_s=5.0)
    assert not D.deliberating(now=0.0, task_start=0.0, plan_s=0.0)  # the default: no pause
