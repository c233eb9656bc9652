"""assistron.core.priors: the closed-form ground truth itself must be right."""

import torch

from assistron.core.priors import (
    GaussianMixturePrior,
    bimodal_prior,
    gaussian_prior,
    smooth_chunk_prior,
)


def test_gaussian_posterior_matches_the_textbook_formula():
    prior = gaussian_prior(1.0, 2.0, shape=(1,))
    post = prior.posterior(torch.tensor([3.0]), 1.0)
    # precision 1/4 + 1 = 1.25 -> var 0.8, mean 0.8 * (1/4 + 3) = 2.6
    assert torch.allclose(post.mean(), torch.tensor([2.6], dtype=torch.float64))
    assert torch.allclose(post.std(), torch.tensor([0.8**0.5], dtype=torch.float64))


def test_unmeasured_elements_keep_the_prior():
    prior = gaussian_prior(0.0, 1.0, shape=(2,))
    post = prior.posterior(torch.tensor([1.0, 5.0]), torch.tensor([1.0, float("inf")]))
    assert torch.allclose(post.mean(), torch.tensor([0.5, 0.0], dtype=torch.float64))


def test_mixture_posterior_reweights_the_modes():
    prior = bimodal_prior(separation=2.0, std=0.3)
    post = prior.posterior(torch.tensor([1.8, 0.0]), 0.5)
    assert torch.exp(post.log_weights)[1] > 0.999


def test_denoiser_at_t_one_is_the_identity_and_at_t_zero_the_mean():
    prior = GaussianMixturePrior(
        [0.3, 0.7],
        torch.tensor([[0.0, 1.0], [2.0, -1.0]]),
        torch.stack([torch.eye(2) * 0.2, torch.eye(2) * 0.5]),
    )
    x = torch.randn(5, 2, dtype=torch.float64)
    assert torch.allclose(prior.denoise(x, 1.0), x)
    assert torch.allclose(prior.denoise(x, 0.0), prior.mean().expand(5, 2))


def test_smooth_chunk_prior_couples_latent_dims_to_executed_ones():
    prior = smooth_chunk_prior(horizon=6, executed_dims=2, latent_dims=2, coupling=0.9)
    x = prior.sample(20000, generator=torch.Generator().manual_seed(0))
    corr = torch.corrcoef(torch.stack([x[:, 3, 0], x[:, 3, 2]]))[0, 1]
    assert corr > 0.85
    assert prior.shape == (6, 4)
