"""Shapes, differentiability and the guidance contract of the embedded policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from assistron.core.flow import sample
from assistron.core.guidance import guided_sample
from assistron.policies.embedded import count_parameters


def test_encode_and_velocity_shapes(policy, obs):
    h, d = policy.layout.horizon, policy.layout.action_dim
    feats = policy.encode(obs, "open the drawer")
    assert feats.batch == 1
    vf = policy.velocity_fn(feats)
    assert vf(torch.randn(h, d), 0.3).shape == (h, d)
    assert vf(torch.randn(5, h, d), 0.3).shape == (5, h, d)
    chunk = policy.sample_actions(obs, prompt="open the drawer")
    assert chunk.shape == (h, d) and torch.isfinite(chunk).all()
    assert policy.unnormalize(chunk).shape == (h, 8)
    with pytest.raises(ValueError, match="a_t must have shape"):
        vf(torch.randn(h, 8), 0.3)


def test_batched_observations_match_single(policy, make_obs):
    obs = [make_obs(i) for i in range(3)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    noise = torch.randn(3, 15, 32)
    out = policy.sample_actions(batch, noise=noise, prompt="open the drawer")
    for i in range(3):
        single = policy.sample_actions(obs[i], noise=noise[i], prompt="open the drawer")
        torch.testing.assert_close(out[i], single, atol=1e-5, rtol=1e-5)


def test_velocity_depends_on_inputs_and_is_differentiable(policy, obs, make_obs):
    f1 = policy.encode(obs, "open the drawer")
    f2 = policy.encode(obs, "put the avocado in the box")
    f3 = policy.encode(make_obs(1), "open the drawer")
    a = torch.randn(15, 32, requires_grad=True)
    v1 = policy.velocity_fn(f1)(a, 0.5)
    assert not torch.allclose(v1, policy.velocity_fn(f2)(a, 0.5))  # language matters
    assert not torch.allclose(v1, policy.velocity_fn(f3)(a, 0.5))  # images/state matter
    assert not torch.allclose(v1, policy.velocity_fn(f1)(a, 0.9))  # time matters
    (g,) = torch.autograd.grad(v1.sum(), a)
    assert g.shape == a.shape and g.abs().sum() > 0
    # frozen weights: VJP guidance differentiates w.r.t. a_t only
    assert all(not p.requires_grad for p in policy.model.parameters())


def test_sigma_inf_guidance_is_bit_identical_to_unguided(policy, obs):
    feats = policy.encode(obs, "open the drawer")
    vf = policy.velocity_fn(feats)
    noise = torch.randn(15, 32, generator=torch.Generator().manual_seed(3))
    u = torch.randn(15, 32)
    ref = sample(vf, noise, num_steps=10)
    for jac in ("identity", "vjp"):
        out = guided_sample(vf, noise, u, math.inf, num_steps=10, jacobian=jac)
        assert torch.equal(out, ref), jac
    # policy.sample_actions is the same unguided sampler
    assert torch.equal(policy.sample_actions(obs, noise=noise, prompt="open the drawer"), ref)


def test_guidance_pulls_measured_dims_only(policy, obs):
    feats = policy.encode(obs, "open the drawer")
    vf = policy.velocity_fn(feats)
    noise = torch.randn(15, 32, generator=torch.Generator().manual_seed(4))
    u_raw = np.array([0.4, -0.3, 0.2, 0.1, -0.2, 0.3, 0.0, 0.0], np.float32)
    sigma = np.array([1e-3] * 7 + [np.inf], np.float32)
    u_n, s_n = policy.normalize_measurement(u_raw, sigma)
    assert torch.isinf(s_n[:, 7:]).all() and torch.isfinite(s_n[:, :7]).all()
    free = sample(vf, noise)
    for jac in ("identity", "vjp"):
        guided = guided_sample(vf, noise, u_n, s_n, jacobian=jac)
        err_free = (free[:, :7] - u_n[:, :7]).abs().mean()
        err_guided = (guided[:, :7] - u_n[:, :7]).abs().mean()
        assert err_guided < 0.5 * err_free, jac
    assert count_parameters(policy.model) > 0


def test_batch_of_chunks_from_one_observation(policy, obs):
    feats = policy.encode(obs, "open the drawer")
    vf = policy.velocity_fn(feats)
    noise = torch.randn(4, 15, 32)
    u_n, s_n = policy.normalize_measurement(np.zeros(8, np.float32), 0.01)
    batch = guided_sample(vf, noise, u_n, s_n, jacobian="vjp")
    assert batch.shape == (4, 15, 32)
    one = guided_sample(vf, noise[2], u_n, s_n, jacobian="vjp")
    torch.testing.assert_close(batch[2], one, atol=1e-5, rtol=1e-5)
