"""Normalization, padding, measurement mapping and input validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from assistron.policies.embedded import EmbeddedProcessor, QuantileStats, tiny_config
from assistron.policies.embedded.processor import latent_mixing


def test_quantile_stats_map_q01_q99_to_unit_interval():
    x = np.random.default_rng(0).normal(size=(5000, 8)) * np.arange(1, 9)
    s = QuantileStats.from_data(x)
    q = torch.tensor(np.quantile(x, [0.01, 0.99], axis=0), dtype=torch.float32)
    torch.testing.assert_close(s.normalize(q[0]), -torch.ones(8), atol=1e-5, rtol=0)
    torch.testing.assert_close(s.normalize(q[1]), torch.ones(8), atol=1e-5, rtol=0)


def test_normalization_round_trip(policy):
    a = torch.randn(4, 15, 8) * 2
    n = policy.normalize(a)
    padded = policy.processor.pad(n)
    assert padded.shape == (4, 15, 32)
    torch.testing.assert_close(policy.unnormalize(padded), a, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(policy.unnormalize(n), a, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="executed dims"):
        policy.normalize(torch.zeros(15, 7))


def test_measurement_scaling(policy):
    u = np.linspace(-0.5, 0.5, 8).astype(np.float32)
    u_n, s_n = policy.normalize_measurement(u, 0.01)
    scale = policy.processor.action_stats.scale
    torch.testing.assert_close(u_n[0, :8], policy.normalize(torch.from_numpy(u)))
    torch.testing.assert_close(s_n[3, :8], 0.01 * scale**2)
    assert torch.isinf(s_n[:, 8:]).all() and (u_n[:, 8:] == 0).all()
    assert u_n.shape == s_n.shape == (15, 32)


def test_latent_padding_is_orthonormal_and_coupled():
    cfg = tiny_config(pad_mode="latent")
    w = latent_mixing(cfg.layout, cfg.latent_seed)
    assert w.shape == (8, 24)
    torch.testing.assert_close(w @ w.T, torch.eye(8), atol=1e-5, rtol=0)
    proc = EmbeddedProcessor(cfg)
    a = torch.randn(15, 8)
    torch.testing.assert_close(proc.pad(a)[:, 8:], a @ w)
    zeros = EmbeddedProcessor(tiny_config()).pad(a)
    assert (zeros[:, 8:] == 0).all()


def test_image_and_prompt_errors(policy, obs):
    bad = dict(obs, exterior_image=np.zeros((48, 48), np.uint8))
    with pytest.raises(ValueError, match="RGB image"):
        policy.encode(bad, "open the drawer")
    wrong_res = dict(obs, wrist_image=np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(ValueError, match="trained on"):
        policy.encode(wrong_res, "open the drawer")
    with pytest.raises(ValueError, match="empty prompt"):
        policy.encode(obs, "   ")
    with pytest.raises(ValueError, match="no instruction"):
        policy.encode(obs)
    missing = {k: v for k, v in obs.items() if k != "joint_position"}
    with pytest.raises(ValueError, match="joint_position"):
        policy.encode(missing, "open the drawer")
    nan_state = dict(obs, joint_position=np.full(7, math.nan, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        policy.encode(nan_state, "open the drawer")
    # the prompt can also come with the observation
    assert policy.encode(dict(obs, prompt="open the drawer")).batch == 1
