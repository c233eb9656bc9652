"""Gymnasium env: spaces, action validation, limits, termination, determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from assistron.sim import ENV_ID
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig, SceneRecoveryEnv


def test_registered_and_observation_layout():
    env = gym.make(ENV_ID, config=EnvConfig(image_size=64))
    obs, info = env.reset(seed=1)
    assert obs["exterior_image"].shape == (64, 64, 3) and obs["exterior_image"].dtype == np.uint8
    assert obs["wrist_image"].shape == (64, 64, 3)
    assert obs["exterior_image"].std() > 5 and obs["wrist_image"].std() > 5  # real pictures
    assert obs["joint_position"].shape == (7,) and obs["gripper_position"].shape == (1,)
    assert obs["object_poses"].shape == (len(env.unwrapped.pose_row_names), 7) == (5, 7)
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (8,)
    assert set(info["success"]) == {
        "open_drawer",
        "grape_in_drawer",
        "avocado_in_box",
        "marker_in_red_cup",
        "toothpaste_in_blue_cup",
    }
    env.close()


def test_a_camera_renders_at_its_own_size_when_asked_lazily_or_not():
    sizes = {"exterior_image": 96, "wrist_image": 48}
    for lazy in (False, True):
        env = SceneRecoveryEnv(EnvConfig(camera_sizes=sizes, lazy_images=lazy))
        obs, _ = env.reset(seed=1)
        assert obs["exterior_image"].shape == (96, 96, 3) and obs["wrist_image"].shape == (
            48,
            48,
            3,
        )
        assert obs["wrist_image"].std() > 5  # a real picture
        assert env.observation_space["exterior_image"].shape == (96, 96, 3)
        assert env.observation_space.contains(dict(obs))
        full = env.render_camera(S.WRIST_CAMERA)  # the env's own size is still there
        assert full.shape == (224, 224, 3)
        env.close()
    with pytest.raises(ValueError, match="the cameras are"):
        EnvConfig(camera_sizes={"side_image": 64})
    with pytest.raises(ValueError, match=r"16\.\.480 pixels"):
        EnvConfig(camera_sizes={"wrist_image": 8})


def test_cameras_off_give_zero_images(blind_env):
    obs, _ = blind_env.reset(seed=0)
    assert not obs["exterior_image"].any() and not obs["wrist_image"].any()


@pytest.mark.parametrize(
    "bad", [np.zeros(7), np.zeros((2, 8)), [0.0] * 9, [np.nan] + [0.0] * 7, [0.0] * 7 + [np.inf]]
)
def test_bad_action_raises_before_physics(blind_env, bad):
    blind_env.reset(seed=0)
    t0 = blind_env.data.time
    q0 = blind_env.data.qpos.copy()
    with pytest.raises(ValueError):
        blind_env.step(bad)
    assert blind_env.data.time == t0
    np.testing.assert_array_equal(blind_env.data.qpos, q0)


def test_joint_velocity_tracking(blind_env):
    obs, _ = blind_env.reset(seed=0)
    q0 = obs["joint_position"].copy()
    v = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, -0.4])
    for _ in range(15):  # one second
        obs, *_ = blind_env.step(np.concatenate([v, [0.0]]))
    np.testing.assert_allclose(obs["joint_position"] - q0, v, atol=0.03)


def test_joint_limits_enforced(blind_env):
    blind_env.reset(seed=0)
    high = blind_env.q_high
    a = np.concatenate([S.JOINT_VELOCITY_LIMITS * 10, [0.0]])  # also beyond velocity limits
    prev = blind_env.data.qpos[blind_env._arm_qadr].copy()
    for _ in range(60):
        obs, *_ = blind_env.step(np.where(np.arange(8) == 0, a, 0.0))
        q = obs["joint_position"]
        assert abs(q[0] - prev[0]) <= S.JOINT_VELOCITY_LIMITS[0] / 15 + 0.02
        prev = q.copy()
    assert q[0] <= high[0] + 1e-3 and q[0] > high[0] - 0.05


def test_gripper_closes_and_reports_event(blind_env):
    obs, _ = blind_env.reset(seed=0)
    assert obs["gripper_position"][0] < 0.05
    events = []
    for _ in range(10):
        obs, _, _, _, info = blind_env.step(np.array([0.0] * 7 + [1.0]))
        events.append(info["gripper_event"])
    assert obs["gripper_position"][0] > 0.95
    assert events[0] == "open->closed" and events[1:] == [None] * 9
    _, _, _, _, info = blind_env.step(np.zeros(8))
    assert info["gripper_event"] == "closed->open"


def test_physics_blow_up_terminates_without_crash(blind_env):
    blind_env.reset(seed=0)
    adr = blind_env._free_qadr["grape"]
    blind_env.data.qvel[blind_env.model.jnt_dofadr[blind_env.model.joint("grape_free").id]] = np.nan
    assert np.isnan(blind_env.data.qvel).any() and adr >= 0
    obs, _, terminated, truncated, info = blind_env.step(np.zeros(8))
    assert terminated and not truncated
    assert info["termination_reason"].startswith("physics")
    assert np.isfinite(obs["joint_position"]).all() and np.isfinite(obs["object_poses"]).all()


def test_time_limit_truncates():
    env = SceneRecoveryEnv(
        EnvConfig(render_exterior=False, render_wrist=False, max_episode_seconds=1.0)
    )
    env.reset(seed=0)
    for k in range(15):
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        assert not terminated
        assert truncated == (k == 14)
    assert info["termination_reason"] == "time_limit"
    assert info["sim_time"] == pytest.approx(1.0)
    assert EnvConfig().max_episode_seconds == 420.0  # the paper's 7 minutes


def test_same_seed_same_trajectory():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (20, 8))
    actions[:, 7] = rng.uniform(0, 1, 20)
    runs = []
    for _ in range(2):
        env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
        env.reset(seed=7)
        for a in actions:
            env.step(a)
        runs.append(env.data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_object_poses_match_bodies(blind_env):
    obs, _ = blind_env.reset(seed=3)
    names = ("grape", "avocado", "marker", "toothpaste", "drawer_handle")
    assert blind_env.pose_row_names == names  # the state prior's checkpoint reads this order
    for k, name in enumerate(names[:-1]):
        np.testing.assert_allclose(
            obs["object_poses"][k, :3],
            blind_env.data.xpos[blind_env.model.body(name).id],
            atol=1e-6,
        )
    handle = blind_env.data.site_xpos[blind_env.model.site("handle").id]
    np.testing.assert_allclose(obs["object_poses"][-1, :3], handle, atol=1e-6)


def test_passes_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = SceneRecoveryEnv(EnvConfig(image_size=32))
    check_env(env, skip_render_check=True)  # spaces, seeding determinism, step/reset API
    env.close()
