"""Rung (d), the paper-regime CONTROL prior: a labelled control (not a VLA) that reaches like
the scripted expert, fails at contact, and is an exact Gaussian flow prior of stated spread."""

import math

import numpy as np
import pytest
import torch

from assistron.core.flow import sample
from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.errors import ConfigError
from assistron.policies.paper_regime import (
    PaperRegimeConfig,
    PaperRegimePrior,
    gaussian_velocity,
    subtask_for_prompt,
    user_weight,
)
from assistron.policies.registry import make_policy
from assistron.sim.env import EnvConfig, SceneRecoveryEnv


@pytest.fixture(scope="module")
def env():
    e = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield e
    e.close()


def test_spec_options_parse_and_errors_name_the_keys():
    prior = make_policy("paper_regime:spread=0.2,grasp_error=0.02")
    assert isinstance(prior, PaperRegimePrior) and prior.privileged
    assert prior.config.spread == 0.2 and prior.config.grasp_error_m == 0.02
    assert "not a VLA" in prior.label
    assert make_policy("paper_regime").config == PaperRegimeConfig()
    with pytest.raises(ConfigError, match="KEY=VALUE with KEY one of"):
        PaperRegimeConfig.parse("spread")
    with pytest.raises(ConfigError, match="unknown paper_regime option 'confidence'; use spread"):
        PaperRegimeConfig.parse("confidence=3")
    with pytest.raises(ConfigError, match=r"spread='wide' is not a valid value \(float\)"):
        PaperRegimeConfig.parse("spread=wide")
    with pytest.raises(ConfigError, match="spread must be > 0"):
        PaperRegimeConfig(spread=0.0)


def test_gaussian_velocity_samples_the_stated_mean_and_spread():
    mean = torch.tensor([[0.5, -1.0, 0.0]])
    std = torch.tensor([0.2, 0.05, 0.0])
    v = gaussian_velocity(mean, std)
    noise = torch.randn(4000, 1, 3, generator=torch.Generator().manual_seed(0))
    x = sample(v, noise, num_steps=200)
    assert torch.allclose(x.mean(0), mean, atol=0.02)
    assert torch.allclose(x.std(0)[0], std, atol=0.01)
    assert torch.all(x[..., 2].abs() < 1e-6)  # zero spread: exactly the mean (padded dims)


def test_correlated_spread_gives_smooth_samples_of_the_same_marginal_spread():
    mean = torch.zeros(15, 2)
    std = torch.tensor([0.2, 0.0])
    v = gaussian_velocity(mean, std, rho=0.95)
    noise = torch.randn(3000, 15, 2, generator=torch.Generator().manual_seed(1))
    x = sample(v, noise, num_steps=200)
    assert torch.allclose(x[..., 0].std(0), torch.full((15,), 0.2), atol=0.015)  # per step
    steps = x[:, 1:, 0] - x[:, :-1, 0]
    assert float(steps.std()) < 0.25 * 0.2 * math.sqrt(2)  # neighbours move together
    assert torch.all(x[..., 1].abs() < 1e-6)


def test_user_weight_is_the_exact_gaussian_posterior_share():
    assert user_weight(0.1, 0.01) == pytest.approx(0.5)
    assert user_weight(0.3, 0.005) == pytest.approx(0.09 / 0.095)


def test_prompts_map_to_sub_tasks():
    assert subtask_for_prompt("please pull the drawer open") == "open_drawer"
    assert subtask_for_prompt("insert the marker into the red cup") == "marker_in_red_cup"
    assert subtask_for_prompt("Place the pen somewhere") == "marker_in_red_cup"
    assert subtask_for_prompt("put the grape in the drawer") == "grape_in_drawer"
    assert subtask_for_prompt("dance") is None


def test_it_reaches_toward_the_object_and_closes_too_high(env):
    obs, _ = env.reset(seed=3)
    prior = PaperRegimePrior()
    tcp = env.data.site_xpos[env.model.site("tcp").id]
    avocado = env.data.xpos[env.model.body("avocado").id]
    start = float(np.linalg.norm(tcp[:2] - avocado[:2]))
    closed_at = None
    for _ in range(300):
        chunk = prior.mean_chunk(obs, "put the avocado in the box")
        assert chunk.shape == (15, 8)
        for a in chunk[:8]:
            obs, *_ = env.step(a)
        if chunk[0, 7] > 0.5:
            closed_at = env.data.site_xpos[env.model.site("tcp").id].copy()
            break
    assert closed_at is not None, "it never tried to grasp"
    assert float(np.linalg.norm(closed_at[:2] - avocado[:2])) < min(0.02, start)  # reached
    grasp_z = max(avocado[2], prior.expert_config.grasp_z_min)
    assert closed_at[2] - grasp_z == pytest.approx(prior.config.grasp_error_m, abs=0.012)


def test_planned_chunks_are_samples_around_the_mean_and_take_guidance(env):
    obs, _ = env.reset(seed=3)
    prior = make_policy("paper_regime:spread=0.1")
    mean = prior.mean_chunk(obs, "open the drawer")
    g = torch.Generator().manual_seed(0)
    plain = prior.plan(ChunkRequest(obs, "open the drawer", generator=g))
    assert plain.shape == (15, 8)
    offsets = plain[:, :7] - mean[:, :7]
    assert np.std(offsets) == pytest.approx(0.1, rel=0.6)  # one draw of a smooth chunk
    assert np.std(np.diff(offsets, axis=0)) < 0.05  # smooth: no step-to-step jitter
    push = np.full(7, 0.5)
    guided = prior.plan(ChunkRequest(obs, "open the drawer", Guidance(push, 0.005), generator=g))
    assert np.mean(guided[:, :7] - mean[:, :7]) > 0.2  # the person moves it (spread > sqrt)
    assert math.isclose(user_weight(0.1, 0.005), 2 / 3)


def test_it_refuses_an_observation_without_object_poses(env):
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="object poses"):
        PaperRegimePrior().encode({"joint_position": obs["joint_position"]}, "open the drawer")


def test_contact_spread_applies_to_chunks_near_contact(env):
    obs, _ = env.reset(seed=3)
    prior = make_policy("paper_regime:contact_spread=0.3")
    _, far_std = prior.encode(obs, "put the avocado in the box")  # reaching: far away
    assert not prior.last_contact and float(far_std[0]) == pytest.approx(0.03 / 0.5)
    for _ in range(60):  # let the mean chunk take the hand down to the avocado
        for a in prior.mean_chunk(obs, "put the avocado in the box")[:8]:
            obs, *_ = env.step(a)
        if prior.last_contact:
            break
    _, near_std = prior.encode(obs, "put the avocado in the box")
    assert prior.last_contact and float(near_std[0]) == pytest.approx(0.3 / 0.5)


def test_a_batch_rolls_the_servo_out_for_every_row_as_alone():
    """The lockstep worker's one call for many episodes (assistron.policies.servo_batch): every
    row's chunk is the solitary plan's, from the frozen start states (mid-task: carrying,
    pulling the drawer, near contact), plain and guided rows mixed."""
    from dataclasses import replace

    from assistron.experiments.start_states import load_dataset, restore, scoring_env
    from assistron.sim.subtasks import get_subtask

    prior = make_policy("paper_regime:contact_spread=0.1")
    scene = scoring_env(render=False)
    try:
        requests = []
        for i, state in enumerate(load_dataset()[::15]):  # 8 states, every sub-task
            obs = {k: np.array(v) for k, v in restore(scene, state).items()}
            guidance = Guidance(np.full(7, 0.05), 0.005) if i % 2 else None
            prompt = get_subtask(state.subtask).prompt
            gen = torch.Generator().manual_seed(i)
            requests.append(ChunkRequest(obs, prompt, guidance, 10, generator=gen))
    finally:
        scene.close()
    alone = [
        prior.plan(replace(r, generator=torch.Generator().manual_seed(i)))
        for i, r in enumerate(requests)
    ]
    together = prior.plan_batch(requests)
    for a, b in zip(alone, together, strict=True):
        assert np.abs(a - b).max() < 1e-9  # measured: bit for bit
    assert len({round(float(c[0, 0]), 6) for c in together}) == len(together)
    assert prior.observation_keys == ("joint_position", "gripper_position", "object_poses")
