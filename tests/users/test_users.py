"""assistron.users: profiles, the seeded population, and a simulated person at the gamepad."""

import numpy as np
import pytest

from assistron.users.profiles import PROFILES, UserProfile, population, profile


def test_population_is_seeded_and_spans_the_profiles():
    a, b = population(17, seed=3), population(17, seed=3)
    assert a == b and len(a) == 17 and len({u.name for u in a}) == 17
    delays = np.array([u.reaction_delay_s for u in a])
    lo, hi = PROFILES["expert"].reaction_delay_s, PROFILES["impaired"].reaction_delay_s
    assert delays.min() < 0.5 * (lo + hi) < delays.max()
    assert population(17, seed=4) != a


def test_unknown_profile_and_bad_parameters_are_clear_errors():
    with pytest.raises(ValueError, match="unknown user profile 'pro'"):
        profile("pro")
    with pytest.raises(ValueError, match="speed_fraction"):
        UserProfile(speed_fraction=2.0)
    with pytest.raises(ValueError, match="population size"):
        population(0)


@pytest.mark.parametrize("name", ["expert", "novice"])
def test_simulated_user_opens_the_drawer_with_the_joystick(name):
    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, run_episode

    result = run_episode(
        EpisodeSpec("direct", profile(name), 0, ("open_drawer",), time_limit_s=60), Models()
    )
    assert result.completed and result.success == {"open_drawer": True}
    # the user drove for most of the episode (Direct joystick) and never spoke
    assert result.joystick_share > 0.5 and result.voice_share == 0.0
    assert 2.0 < result.completion_time < 60.0


def test_slower_users_take_longer():
    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, run_episode

    times = [
        run_episode(
            EpisodeSpec("direct", profile(n), 0, ("open_drawer",), time_limit_s=90), Models()
        ).completion_time
        for n in ("expert", "impaired")
    ]
    assert times[0] < times[1]


def test_voice_user_speaks_each_new_subtask_in_its_own_words():
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.subtasks import get_subtask
    from assistron.users.simulated import SimulatedUser

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    env.reset(seed=0)
    user = SimulatedUser(env, profile("novice"), method="vla", subtasks=("avocado_in_box",))
    obs = env._obs()
    inputs = [user.read(obs, k / 15.0) for k in range(60)]
    talking = [u.talk for u in inputs]
    assert talking[0] and not talking[-1]
    transcripts = [u.transcript for u in inputs if u.transcript]
    phrases = get_subtask("avocado_in_box").user_phrases
    assert transcripts == [phrases[profile("novice").prompt_style]]
    assert all(not np.any(u.twist) for u in inputs)  # voice only: never the joystick


def test_user_moves_on_when_the_object_fell_off_the_table():
    import mujoco

    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.randomization import parked_pose
    from assistron.users.simulated import SimulatedUser

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    env.reset(seed=0)
    pos, quat = parked_pose("marker")  # as if knocked to the floor
    a = env._free_qadr["marker"]
    env.data.qpos[a : a + 3], env.data.qpos[a + 3 : a + 7] = pos, quat
    mujoco.mj_forward(env.model, env.data)
    user = SimulatedUser(
        env,
        profile("expert"),
        method="direct",
        subtasks=("marker_in_red_cup", "toothpaste_in_blue_cup"),
    )
    obs = env._obs()
    for k in range(5):
        out = user.read(obs, k / 15.0)  # no exception: the lost object is not a device fault
        assert not out.estop
    assert user.subtask == "toothpaste_in_blue_cup"
    env.close()
