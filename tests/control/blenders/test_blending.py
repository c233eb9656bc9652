"""The blenders' math: direct, linear_blend and diffusion_assist (the paper's baselines)."""

import pytest
import torch

from assistron.control.blenders.diffusion import diffusion_assist
from assistron.control.blenders.direct import direct
from assistron.control.blenders.linear import linear_blend
from assistron.core.priors import gaussian_prior


def test_direct_executes_u():
    u = torch.randn(15, 8)
    out = direct(u)
    assert torch.equal(out, u) and out is not u
    with pytest.raises(ValueError, match="NaN"):
        direct(torch.tensor([float("nan")]))


def test_linear_blend_formula_and_mask():
    a, u = torch.zeros(15, 8), torch.ones(15, 8)
    assert torch.allclose(linear_blend(a, u, 0.25), torch.full((15, 8), 0.25))
    mask = torch.zeros(15, 8, dtype=torch.bool)
    mask[:, :7] = True
    out = linear_blend(a, u, 0.5, mask=mask)
    assert torch.all(out[:, :7] == 0.5) and torch.all(out[:, 7] == 0)
    with pytest.raises(ValueError, match="alpha"):
        linear_blend(a, u, 1.5)
    with pytest.raises(ValueError, match="u has shape"):
        linear_blend(a, torch.ones(15, 7), 0.5)


def test_diffusion_assist_starts_from_noised_command_and_pure_noise_elsewhere():
    seen = {}

    def recorder(a, t):
        seen.setdefault("first", (a.clone(), t))
        return torch.zeros_like(a)

    noise = torch.randn(15, 32, generator=torch.Generator().manual_seed(0))
    u = torch.ones(15, 32)
    mask = torch.zeros(15, 32, dtype=torch.bool)
    mask[:, :8] = True
    out = diffusion_assist(recorder, noise, u, gamma=0.3, num_steps=10, mask=mask)
    start, t0 = seen["first"]
    assert t0 == pytest.approx(0.7)
    assert torch.allclose(start[:, :8], 0.7 * u[:, :8] + 0.3 * noise[:, :8])
    assert torch.equal(start[:, 8:], noise[:, 8:])
    assert torch.allclose(out, start)  # zero velocity: nothing moves


def test_diffusion_assist_with_gamma_one_is_the_unguided_sampler():
    prior = gaussian_prior(0.5, 0.3, shape=(4,))
    noise = torch.randn(10, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    from assistron.core.flow import sample

    out = diffusion_assist(prior.velocity, noise, torch.zeros(4), gamma=1.0)
    assert torch.equal(out, sample(prior.velocity, noise, 10))


def test_diffusion_assist_rejects_bad_gamma():
    with pytest.raises(ValueError, match="gamma"):
        diffusion_assist(lambda a, t: a, torch.zeros(3), torch.zeros(3), gamma=1.2)
