"""Closed-form action priors with exact flow-matching velocity fields and exact posteriors.

These are the ground truth against which guidance is proven (tests, ``benchmarks/guidance.py``,
the guidance demo). For a prior ``p(a1)`` and the paper's path ``a_t = t a1 + (1-t) eps``, the
marginal velocity is ``v(a_t, t) = (E[a1 | a_t] - a_t) / (1 - t)`` (Appendix, Eq. flow), and for
Gaussian components ``E[a1 | a_t]`` is linear in ``a_t``. A chunk of any shape is flattened to
``n`` numbers; covariances are full ``n x n`` matrices so temporally correlated chunks are
expressible. Everything is differentiable in ``a_t`` (the VJP guidance needs it).

The measurement model is the paper's: ``u ~ N(a1, diag(sigma_u))`` with ``sigma_u`` a variance
per element and ``inf`` for "not measured".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

_T_MAX = 1.0 - 1e-9  # the velocity (E[a1|a_t] - a_t)/(1-t) is evaluated for t < 1 only


@dataclass(frozen=True)
class _Component:
    mean: Tensor  # (n,)
    cov: Tensor  # (n, n)
    evals: Tensor  # (n,)
    evecs: Tensor  # (n, n)

    @classmethod
    def make(cls, mean: Tensor, cov: Tensor) -> _Component:
        cov = 0.5 * (cov + cov.T)
        evals, evecs = torch.linalg.eigh(cov)
        if (evals <= 0).any():
            raise ValueError("prior covariance must be positive definite")
        return cls(mean, cov, evals, evecs)

    def denoise(self, a_t: Tensor, t: float) -> Tensor:
        """``E[a1 | a_t]`` for this Gaussian component; ``a_t`` is (B, n)."""
        gain = t * self.evals / (t * t * self.evals + (1.0 - t) ** 2)
        z = (a_t - t * self.mean) @ self.evecs
        return self.mean + (z * gain) @ self.evecs.T

    def log_marginal(self, a_t: Tensor, t: float) -> Tensor:
        """``ln N(a_t; t m, t^2 C + (1-t)^2 I)``; ``a_t`` is (B, n) -> (B,)."""
        var = t * t * self.evals + (1.0 - t) ** 2
        z = (a_t - t * self.mean) @ self.evecs
        n = self.mean.numel()
        return (
            -0.5 * ((z * z) / var).sum(-1)
            - 0.5 * torch.log(var).sum()
            - 0.5 * n * math.log(2 * math.pi)
        )


def _flatten(x: Tensor, shape: torch.Size) -> tuple[Tensor, torch.Size]:
    n = math.prod(shape)
    batch = x.shape[: x.ndim - len(shape)]
    if tuple(x.shape[x.ndim - len(shape) :]) != tuple(shape):
        raise ValueError(f"expected trailing shape {tuple(shape)}; got {tuple(x.shape)}")
    return x.reshape(-1, n), batch


def _measured(sigma_u: float | Tensor, n: int, shape: torch.Size) -> tuple[Tensor, Tensor]:
    sigma = torch.as_tensor(sigma_u, dtype=torch.float64).expand(shape).reshape(n)
    return torch.isfinite(sigma), sigma


class GaussianMixturePrior:
    """``p(a1) = sum_k pi_k N(m_k, C_k)`` over chunks of ``shape``; one component = Gaussian."""

    def __init__(
        self,
        weights: Tensor | list[float],
        means: Tensor,
        covs: Tensor,
        shape: tuple[int, ...] | None = None,
    ) -> None:
        means = torch.as_tensor(means, dtype=torch.float64)
        covs = torch.as_tensor(covs, dtype=torch.float64)
        weights = torch.as_tensor(weights, dtype=torch.float64)
        k, n = means.shape
        if covs.shape != (k, n, n) or weights.shape != (k,):
            raise ValueError("means (K, n), covs (K, n, n) and weights (K,) must agree")
        if (weights <= 0).any():
            raise ValueError("mixture weights must be positive")
        self.shape = torch.Size(shape if shape is not None else (n,))
        if math.prod(self.shape) != n:
            raise ValueError(f"shape {tuple(self.shape)} does not hold {n} numbers")
        self.log_weights = torch.log(weights / weights.sum())
        self.components = [_Component.make(means[i], covs[i]) for i in range(k)]

    @property
    def dim(self) -> int:
        """Number of scalars in one chunk."""
        return math.prod(self.shape)

    def denoise(self, a_t: Tensor, t: float) -> Tensor:
        """``E[a1 | a_t]`` (Tweedie), exact; any batch shape in front of ``shape``."""
        flat, batch = _flatten(a_t, self.shape)
        x = flat.to(torch.float64)
        means = torch.stack([c.denoise(x, t) for c in self.components], 0)  # (K, B, n)
        if len(self.components) == 1:
            out = means[0]
        else:
            logits = torch.stack([c.log_marginal(x, t) for c in self.components], 0)
            resp = torch.softmax(logits + self.log_weights[:, None], dim=0)
            out = (resp[..., None] * means).sum(0)
        return out.to(a_t.dtype).reshape(*batch, *self.shape)

    def velocity(self, a_t: Tensor, t: float) -> Tensor:
        """Exact marginal velocity ``(E[a1 | a_t] - a_t) / (1 - t)`` (paper convention)."""
        t = min(float(t), _T_MAX)
        return (self.denoise(a_t, t) - a_t) / (1.0 - t)

    def sample(self, num: int, generator: torch.Generator | None = None) -> Tensor:
        """Exact samples ``(num, *shape)`` in float64."""
        probs = torch.exp(self.log_weights)
        idx = torch.multinomial(probs, num, replacement=True, generator=generator)
        out = torch.empty(num, self.dim, dtype=torch.float64)
        for k, comp in enumerate(self.components):
            sel = idx == k
            z = torch.randn(int(sel.sum()), self.dim, dtype=torch.float64, generator=generator)
            out[sel] = comp.mean + (z * comp.evals.sqrt()) @ comp.evecs.T
        return out.reshape(num, *self.shape)

    def posterior(self, u: Tensor, sigma_u: float | Tensor) -> GaussianMixturePrior:
        """The exact posterior ``p(a1 | u)`` for ``u ~ N(a1, diag(sigma_u))``, a mixture again."""
        n = self.dim
        obs, sigma = _measured(sigma_u, n, self.shape)
        u = torch.as_tensor(u, dtype=torch.float64).reshape(n)
        if not obs.any():
            return self
        precision_u = torch.zeros(n, dtype=torch.float64)
        precision_u[obs] = 1.0 / sigma[obs].clamp_min(1e-300)
        means, covs, logw = [], [], []
        for log_pi, comp in zip(self.log_weights, self.components, strict=True):
            if (sigma[obs] == 0).any():
                raise ValueError("exact posterior needs sigma_u > 0 on measured elements")
            prec = torch.linalg.inv(comp.cov) + torch.diag(precision_u)
            cov = torch.linalg.inv(prec)
            cov = 0.5 * (cov + cov.T)
            mean = cov @ (torch.linalg.solve(comp.cov, comp.mean) + precision_u * u)
            # evidence N(u_obs; m_obs, C_obs + Sigma_obs)
            c_obs = comp.cov[obs][:, obs] + torch.diag(sigma[obs])
            r = u[obs] - comp.mean[obs]
            ll = -0.5 * r @ torch.linalg.solve(c_obs, r) - 0.5 * torch.logdet(c_obs)
            means.append(mean)
            covs.append(cov)
            logw.append(log_pi + ll)
        weights = torch.softmax(torch.stack(logw), 0)
        return GaussianMixturePrior(weights, torch.stack(means), torch.stack(covs), self.shape)

    def mean(self) -> Tensor:
        """Mixture mean, shaped like one chunk."""
        w = torch.exp(self.log_weights)
        m = sum(wk * c.mean for wk, c in zip(w, self.components, strict=True))
        return torch.as_tensor(m).reshape(self.shape)

    def std(self) -> Tensor:
        """Marginal standard deviation per element (law of total variance)."""
        w = torch.exp(self.log_weights)
        mu = self.mean().reshape(-1)
        var = sum(
            wk * (c.cov.diagonal() + (c.mean - mu) ** 2)
            for wk, c in zip(w, self.components, strict=True)
        )
        return torch.as_tensor(var).sqrt().reshape(self.shape)


def gaussian_prior(
    mean: Tensor | float, std: Tensor | float, shape: tuple[int, ...] = (1,)
) -> GaussianMixturePrior:
    """``N(mean, diag(std^2))`` over chunks of ``shape``."""
    n = math.prod(shape)
    m = torch.as_tensor(mean, dtype=torch.float64).expand(shape).reshape(1, n)
    s = torch.as_tensor(std, dtype=torch.float64).expand(shape).reshape(n)
    return GaussianMixturePrior([1.0], m.clone(), torch.diag(s * s)[None], shape)


def bimodal_prior(
    separation: float = 2.0,
    std: float = 0.35,
    dim: int = 2,
    weights: tuple[float, float] = (
        0.5,
        0.5,
    ),
) -> GaussianMixturePrior:
    """Two isotropic modes at ``+-separation`` on the first axis (the paper's multimodality)."""
    means = torch.zeros(2, dim, dtype=torch.float64)
    means[0, 0], means[1, 0] = -separation, separation
    covs = torch.stack([torch.eye(dim, dtype=torch.float64) * std**2] * 2)
    return GaussianMixturePrior(list(weights), means, covs, (dim,))


def smooth_chunk_prior(
    horizon: int = 15,
    executed_dims: int = 2,
    latent_dims: int = 2,
    length_scale: float = 4.0,
    amplitude: float = 0.8,
    coupling: float = 0.9,
    jitter: float = 1e-6,
) -> GaussianMixturePrior:
    """A temporally correlated chunk prior ``(horizon, executed_dims + latent_dims)``.

    Each dimension is a squared-exponential Gaussian process over the ``horizon`` steps, and the
    latent dims are coupled to the executed ones with correlation ``coupling`` -- the structure
    that pi0.5's padded dims 8..31 carry and that diffusion assistance breaks by filling them
    with fresh noise (Appendix, "Discussion on Diffusion Assistance").
    """
    d = executed_dims + latent_dims
    steps = torch.arange(horizon, dtype=torch.float64)
    k_time = amplitude**2 * torch.exp(
        -0.5 * (steps[:, None] - steps[None, :]) ** 2 / length_scale**2
    )
    k_dims = torch.eye(d, dtype=torch.float64)
    for j in range(latent_dims):
        i = j % executed_dims
        k_dims[i, executed_dims + j] = k_dims[executed_dims + j, i] = coupling
    # the dims mix is PSD when every latent couples to one distinct executed dim with |c| < 1
    cov = torch.kron(k_time, k_dims) + jitter * torch.eye(horizon * d, dtype=torch.float64)
    mean = torch.zeros(1, horizon * d, dtype=torch.float64)
    return GaussianMixturePrior([1.0], mean, cov[None], (horizon, d))
