"""Posterior fidelity of the blending methods on closed-form priors (paper Sec. 4 and 5.2).

Shared by ``benchmarks/guidance.py`` and the guidance demo: run every method from the same
noise on a prior whose exact posterior is known, and score how close each lands.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from assistron.control.blenders.diffusion import diffusion_assist
from assistron.core import flow, guidance
from assistron.core.priors import GaussianMixturePrior
from assistron.util.registry import Registry


@dataclass(frozen=True)
class MethodConfig:
    """Knobs of the compared methods.

    ``linear_alpha=None`` uses the Gaussian-optimal share ``s^2 / (s^2 + sigma_u)`` per element
    (``s`` = prior marginal std), which makes linear blending's *mean* exact for a Gaussian
    prior -- the fairest setting for it. ``prior_std=None`` gives the VJP guidance the prior's
    true marginal std (the "right prior_std" of the design notes).
    """

    num_steps: int = 10
    max_weight: float | None = None
    linear_alpha: float | None = None
    gamma: float = 0.5
    prior_std: float | Tensor | None = None


Run = Callable[[GaussianMixturePrior, Tensor, Tensor, Tensor, MethodConfig], Tensor]
"""``run(prior, u, sigma, noise, config) -> samples``: one method on a closed-form prior."""

FIDELITY_METHODS: Registry[Run] = Registry("fidelity method")
"""Every method :func:`run_methods` compares, by name (in the paper's order)."""


@FIDELITY_METHODS.register("identity", "posterior guidance, identity Jacobian (the paper's)")
def _identity(prior, u, sigma, noise, config: MethodConfig) -> Tensor:
    return guidance.guided_sample(
        prior.velocity, noise, u, sigma, config.num_steps, "identity", config.max_weight
    )


@FIDELITY_METHODS.register("vjp", "posterior guidance, exact vector-Jacobian product")
def _vjp(prior, u, sigma, noise, config: MethodConfig) -> Tensor:
    std = prior.std().to(noise.dtype)
    prior_std = std if config.prior_std is None else config.prior_std
    return guidance.guided_sample(
        prior.velocity, noise, u, sigma, config.num_steps, "vjp", None, prior_std
    )


@FIDELITY_METHODS.register("linear", "linear blending of an unguided sample")
def _linear(prior, u, sigma, noise, config: MethodConfig) -> Tensor:
    std = prior.std().to(noise.dtype)
    vla = flow.sample(prior.velocity, noise, config.num_steps)
    if config.linear_alpha is None:
        alpha = std**2 / (std**2 + sigma)
    else:
        alpha = torch.full_like(sigma, config.linear_alpha)
    return (1 - alpha) * vla + alpha * u


@FIDELITY_METHODS.register("diffusion", "diffusion assist from a partial noising of u")
def _diffusion(prior, u, sigma, noise, config: MethodConfig) -> Tensor:
    return diffusion_assist(
        prior.velocity, noise, u, config.gamma, config.num_steps, torch.isfinite(sigma)
    )


METHODS: tuple[str, ...] = FIDELITY_METHODS.names()


def run_methods(
    prior: GaussianMixturePrior,
    u: Tensor,
    sigma_u: float | Tensor,
    noise: Tensor,
    config: MethodConfig = MethodConfig(),
    methods: tuple[str, ...] | None = None,
) -> dict[str, Tensor]:
    """Samples of each method in ``methods`` (default: every registered one) from the same
    ``noise`` (``(N, *prior.shape)``)."""
    sigma = torch.as_tensor(sigma_u, dtype=noise.dtype).expand(prior.shape)
    names = FIDELITY_METHODS.names() if methods is None else methods
    return {n: FIDELITY_METHODS.get(n)(prior, u, sigma, noise, config) for n in names}


def fidelity(samples: Tensor, posterior: GaussianMixturePrior) -> dict[str, float]:
    """Mean error in posterior stds and std ratio (worst element), plus a 1-D Wasserstein-1.

    ``w1_over_std`` compares sorted samples of the first element with exact posterior samples;
    for multimodal posteriors it catches what mean and std miss.
    """
    flat = samples.reshape(samples.shape[0], -1).to(torch.float64)
    mean, std = posterior.mean().reshape(-1), posterior.std().reshape(-1)
    mean_err = ((flat.mean(0) - mean).abs() / std).max().item()
    ratio = flat.std(0) / std
    worst = ratio[(ratio - 1).abs().argmax()].item()
    exact = posterior.sample(flat.shape[0], generator=torch.Generator().manual_seed(0))
    exact = exact.reshape(flat.shape[0], -1)[:, 0].sort().values
    w1 = (flat[:, 0].sort().values - exact).abs().mean().item() / std[0].item()
    return {"mean_err_over_std": mean_err, "std_ratio": worst, "w1_over_std": w1}


def mode_shares(samples: Tensor, threshold: float = 1.0) -> dict[str, float]:
    """Share of samples in the right mode (x0 > thr), the left mode and between (|x0| < thr)."""
    x0 = samples.reshape(samples.shape[0], -1)[:, 0]
    return {
        "right_mode": (x0 > threshold).double().mean().item(),
        "left_mode": (x0 < -threshold).double().mean().item(),
        "between": (x0.abs() <= threshold).double().mean().item(),
    }
