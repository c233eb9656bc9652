"""Posterior guidance: fold the user's command into the VLA's flow-matching denoising.

Paper Sec. 4 and Appendix "Derivation of the Flow Matching Guidance": with the command a
measurement ``u ~ N(a1, Sigma_u)`` of the intended chunk, the term added to the VLA's velocity is
``g = w(t) * (u - a1_hat)^T (r_t^2 I + Sigma_u)^{-1} d a1_hat / d a_t``, ``w(t) = min((1 - t) / t,
max_weight)``, ``r_t^2 = s^2 (1-t)^2 / ((1-t)^2 + s^2 t^2)``, time as in :mod:`assistron.core.flow`.
Conventions: ``sigma_u`` is the diagonal of ``Sigma_u`` (a variance per chunk element in the
policy's normalized action space; ``inf`` = not measured, exactly zero guidance there);
``prior_std`` is ``s`` (``1`` is the paper's assumption); ``jacobian="identity"`` is the paper's
``d a1_hat / d a_t ~ I``, ``jacobian="vjp"`` the exact vector-Jacobian product through autograd
(default: no clamp, :func:`resolve_max_weight`). The derivation and the clamp's defaults are in
``docs/decisions.md``; ``docs/guidance.md`` has the measurements behind them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from assistron.core.flow import Velocity, check_time, one_step_estimate, sample
from assistron.errors import ConfigError

Jacobian = Literal["identity", "vjp"]

DEFAULT_MAX_WEIGHT = 5.0
"""Default clamp of the guidance weight ``(1-t)/t`` (the authors' value; see module doc)."""


def guidance_weight(t: float, max_weight: float = DEFAULT_MAX_WEIGHT) -> float:
    """``w(t) = sigma_t^2 d ln(alpha_t/sigma_t)/dt = (1-t)/t``, clamped at ``max_weight``."""
    t = check_time(t)
    if not max_weight > 0:  # rejects NaN and non-positive values
        raise ConfigError(f"max_weight must be positive (or inf); got {max_weight}")
    if t == 0.0:
        if math.isinf(max_weight):
            raise ConfigError(
                "the guidance weight (1-t)/t is infinite at t=0; pass a finite max_weight"
            )
        return float(max_weight)
    return min((1.0 - t) / t, float(max_weight))


def resolve_max_weight(jacobian: Jacobian, max_weight: float | None) -> float:
    """The clamp in force: an explicit ``max_weight``, else the default of the method.

    ``identity``: :data:`DEFAULT_MAX_WEIGHT`. ``vjp``: no clamp (``inf``). With the exact
    Jacobian the product ``w(t) J`` stays finite as ``t -> 0`` (it tends to the prior covariance)
    while ``J -> 0``; a VJP cannot form that limit at ``t = 0`` itself, so there the unclamped
    VJP guidance contributes nothing -- the first Euler step is unguided, an ``O(1/num_steps)``
    error that vanishes as the step count grows. A clamp would instead bias every step with
    ``(1-t)/t > max_weight``, i.e. a fixed interval near ``t = 0``, whatever the step count.
    """
    if max_weight is not None:
        return float(max_weight)
    return DEFAULT_MAX_WEIGHT if jacobian == "identity" else math.inf


def posterior_variance(t: float, prior_std: float | Tensor = 1.0) -> float | Tensor:
    """``r_t^2 = s^2 (1-t)^2 / ((1-t)^2 + s^2 t^2)``: Var[a1 | a_t] for a N(., s^2) prior.

    With ``s = 1`` this is the paper's ``(1-t)^2 / ((1-t)^2 + t^2)`` (Eq. guidance3).
    """
    t = check_time(t)
    s2 = prior_std * prior_std
    return s2 * (1.0 - t) ** 2 / ((1.0 - t) ** 2 + s2 * t**2)


@dataclass(frozen=True)
class Measurement:
    """The user's measurement ``u ~ N(a1, diag(sigma_u))``, validated once (paper Sec. 4).

    ``measured`` marks elements with a finite variance; ``safe_sigma`` has ``inf`` replaced by
    1 so the per-step arithmetic never touches an infinity (the result is masked to 0 there).
    Building it once per chunk keeps the per-step cost of guidance to a few elementwise ops.
    """

    u: Tensor
    sigma: Tensor
    measured: Tensor
    safe_sigma: Tensor
    measured_f: Tensor

    @classmethod
    def make(cls, u: Tensor, sigma_u: float | Tensor) -> Measurement:
        """Validate ``u`` (finite) and ``sigma_u`` (>= 0, not NaN; ``inf`` = not measured)."""
        if not isinstance(u, Tensor):
            u = torch.as_tensor(u)
        if not torch.is_floating_point(u):
            u = u.to(torch.get_default_dtype())
        if u.ndim == 0:
            raise ValueError("u must have the shape of the action chunk; got a scalar")
        if not torch.isfinite(u).all():
            raise ValueError(
                "u contains NaN or Inf; mark unmeasured elements with sigma_u = inf and give u "
                "any finite value (e.g. 0) there"
            )
        sigma = torch.as_tensor(sigma_u, dtype=u.dtype, device=u.device)
        if sigma.ndim != 0 and sigma.shape != u.shape:
            raise ValueError(
                f"sigma_u has shape {tuple(sigma.shape)} but u has shape {tuple(u.shape)}; "
                "pass one variance per chunk element, or a scalar"
            )
        if torch.isnan(sigma).any():
            raise ValueError("sigma_u contains NaN; use inf for 'not measured'")
        if (sigma < 0).any():
            raise ValueError("sigma_u must be >= 0 (it is the variance of the measurement u)")
        sigma = sigma.expand_as(u)
        measured = torch.isfinite(sigma)
        safe = torch.where(measured, sigma, torch.ones_like(sigma))
        return cls(u, sigma, measured, safe, measured.to(u.dtype))

    def check_chunk(self, chunk: Tensor) -> None:
        """Raise unless ``chunk`` has ``u``'s shape, or is a batch of such chunks."""
        if not isinstance(chunk, Tensor):
            raise ValueError(f"the action chunk must be a torch.Tensor; got {type(chunk).__name__}")
        shape = tuple(self.u.shape)
        if tuple(chunk.shape) != shape and tuple(chunk.shape[1:]) != shape:
            raise ValueError(
                f"u has shape {shape} but the action chunk has shape {tuple(chunk.shape)}; "
                f"pass one value per chunk element (a batch of chunks may share one u of shape "
                f"{tuple(chunk.shape[1:])})"
            )

    def residual(self, a1_hat: Tensor, t: float, prior_std: float | Tensor = 1.0) -> Tensor:
        """``(r_t^2 I + Sigma_u)^{-1} (u - a1_hat)``, exactly 0 where ``sigma_u = inf``.

        Written as ``(u - a1_hat) * mask / (Sigma_u + r_t^2)`` with ``inf`` pre-replaced, so a
        step costs a handful of elementwise ops (``benchmarks/guidance.py`` times it).
        """
        if t >= 1.0:  # r_t^2 = 0: the formula is 0/0 for exact measurements; w(1) = 0 anyway
            return torch.zeros_like(a1_hat)
        gain = self.measured_f / (self.safe_sigma + posterior_variance(t, prior_std))
        return (self.u - a1_hat) * gain


def posterior_guidance(
    a1_hat: Tensor,
    u: Tensor,
    t: float,
    sigma_u: float | Tensor,
    max_weight: float = DEFAULT_MAX_WEIGHT,
    prior_std: float | Tensor = 1.0,
) -> Tensor:
    """Guidance term of paper Eq. (guidance3), elementwise with diagonal ``Sigma_u``.

    ``g = min((1-t)/t, max_weight) * (u - a1_hat) / (r_t^2 + sigma_u)`` where ``sigma_u`` is
    the measurement variance per element (``inf`` = not measured -> 0). At ``t = 1`` the weight
    is 0 and so is ``g``. ``u`` and ``sigma_u`` have the chunk's shape (or, for a batch of
    chunks, the shape of one chunk); ``sigma_u`` may also be a scalar.
    """
    t = check_time(t)
    if not isinstance(a1_hat, Tensor):
        raise ValueError(f"a1_hat must be a torch.Tensor; got {type(a1_hat).__name__}")
    m = Measurement.make(torch.as_tensor(u, dtype=a1_hat.dtype, device=a1_hat.device), sigma_u)
    m.check_chunk(a1_hat)
    w = guidance_weight(t, max_weight)
    if w == 0.0:
        return torch.zeros_like(a1_hat)
    return w * m.residual(a1_hat, t, prior_std)


def guided_velocity(
    velocity: Velocity,
    u: Tensor | Measurement,
    sigma_u: float | Tensor | None = None,
    jacobian: Jacobian = "identity",
    max_weight: float | None = None,
    prior_std: float | Tensor = 1.0,
) -> Velocity:
    """Wrap ``velocity(a_t, t)`` as ``v + g`` (paper Sec. 4), usable in any denoising loop.

    ``jacobian="identity"`` is the paper's Eq. (guidance3). ``jacobian="vjp"`` keeps the
    Jacobian of Eq. (guidance2): ``g = w(t) * J^T (r_t^2 + Sigma_u)^{-1} (u - a1_hat)`` with
    ``J = d a1_hat / d a_t``, computed as one vector-Jacobian product through autograd (one extra
    backward pass of the velocity network per step). ``max_weight=None`` picks the method's
    default clamp (:func:`resolve_max_weight`). ``u`` may be a prepared :class:`Measurement`.
    """
    if jacobian not in ("identity", "vjp"):
        raise ConfigError(f"jacobian must be 'identity' or 'vjp'; got {jacobian!r}")
    clamp = resolve_max_weight(jacobian, max_weight)
    guidance_weight(0.5, clamp)  # validate the clamp once, up front
    if isinstance(u, Measurement):
        m = u
    else:
        if sigma_u is None:
            raise ValueError("sigma_u is required (use inf for 'not measured')")
        m = Measurement.make(u, sigma_u)

    def guided(a_t: Tensor, t: float) -> Tensor:
        t = check_time(t)
        m.check_chunk(a_t)
        if jacobian == "vjp" and t == 0.0 and math.isinf(clamp):
            return velocity(a_t, t)  # see resolve_max_weight: w J -> finite, J -> 0
        w = guidance_weight(t, clamp)
        if jacobian == "identity":
            v = velocity(a_t, t)
            if w == 0.0:
                return v
            a1_hat = torch.add(a_t, v, alpha=1.0 - t)  # one_step_estimate, fused
            return torch.add(v, m.residual(a1_hat, t, prior_std), alpha=w)
        with torch.enable_grad():
            a = a_t.detach().requires_grad_(True)
            v = velocity(a, t)
            if w == 0.0:
                return v.detach()
            a1_hat = one_step_estimate(a, v, t)
            residual = m.residual(a1_hat.detach(), t, prior_std)
            (vjp,) = torch.autograd.grad(a1_hat, a, grad_outputs=residual)
        return v.detach() + w * vjp

    return guided


def guided_sample(
    velocity: Velocity,
    noise: Tensor,
    u: Tensor,
    sigma_u: float | Tensor,
    num_steps: int = 10,
    jacobian: Jacobian = "identity",
    max_weight: float | None = None,
    prior_std: float | Tensor = 1.0,
) -> Tensor:
    """Sample the posterior ``p(a1 | u)`` by Euler-integrating ``v + g`` from noise (Sec. 4).

    With ``sigma_u = inf`` everywhere this reproduces :func:`assistron.core.flow.sample` bit for
    bit.
    """
    if not isinstance(noise, Tensor):
        raise ValueError(f"noise must be a torch.Tensor; got {type(noise).__name__}")
    m = Measurement.make(torch.as_tensor(u, dtype=noise.dtype, device=noise.device), sigma_u)
    m.check_chunk(noise)
    field = guided_velocity(velocity, m, None, jacobian, max_weight, prior_std)
    return sample(field, noise, num_steps=num_steps)


def chunk_sigma_u(
    horizon: int,
    action_dim: int,
    variance: float | Tensor,
    measured_dims: int | slice | Tensor = 7,
    measured_steps: int | None = None,
) -> Tensor:
    """Diagonal ``Sigma_u`` for an ``(horizon, action_dim)`` chunk.

    ``variance`` (scalar or one value per measured dim) on the measured dims of the first
    ``measured_steps`` steps (all steps by default: the paper repeats ``u`` over H), ``inf``
    elsewhere -- e.g. the gripper (dim 7) and pi0.5's padded dims 8..31.
    """
    if horizon < 1 or action_dim < 1:
        raise ValueError(f"horizon and action_dim must be >= 1; got {horizon}, {action_dim}")
    sigma = torch.full((horizon, action_dim), math.inf)
    if isinstance(measured_dims, int):
        dims: slice | Tensor = slice(0, measured_dims)
    else:
        dims = measured_dims
    steps = slice(0, horizon if measured_steps is None else measured_steps)
    block = sigma[steps, dims]
    values = torch.as_tensor(variance, dtype=sigma.dtype).expand_as(block)
    if torch.isnan(values).any() or (values < 0).any():
        raise ValueError(f"variance must be >= 0 and not NaN; got {variance}")
    sigma[steps, dims] = values
    return sigma


# --------------------------------------------------------------------------- the frozen prefix

DEFAULT_PREFIX_MAX_WEIGHT = 10.0
"""Clamp of the prefix guidance weight (LeRobot's ``RTCConfig.max_guidance_weight``)."""


def prefix_weights(delay: int, execution_horizon: int, horizon: int) -> Tensor:
    """Real-time chunking's soft mask over a chunk's steps (Black et al.; LeRobot's ``LINEAR``
    schedule): 1 on the first ``delay`` steps (they execute while the chunk is computed and
    must match the previous chunk), then a linear ramp down to 0 at ``execution_horizon``, 0
    after it. ``delay`` is capped at ``execution_horizon``."""
    if not (0 <= delay and 0 <= execution_horizon <= horizon and horizon >= 1):
        raise ValueError(
            f"need 0 <= delay, 0 <= execution_horizon <= horizon; got {delay}, "
            f"{execution_horizon}, {horizon}"
        )
    start = min(delay, execution_horizon)
    ramp = execution_horizon - start
    weights = torch.zeros(horizon)
    weights[:start] = 1.0
    if ramp > 0:
        weights[start:execution_horizon] = torch.linspace(1, 0, ramp + 2)[1:-1]
    return weights


def prefix_guidance_weight(t: float, max_weight: float = DEFAULT_PREFIX_MAX_WEIGHT) -> float:
    """RTC's weight ``min((1-t)/t / r_t^2, max_weight)`` with ``r_t^2`` of a unit prior: the
    posterior weight of an exact (zero-variance) measurement, as LeRobot computes it (its
    ``inf`` at ``t = 0`` becomes ``max_weight``, its ``0 * inf`` at ``t = 1`` becomes 0)."""
    t = check_time(t)
    if t == 0.0:
        return float(max_weight)
    if t == 1.0:
        return 0.0
    inv_r2 = ((1.0 - t) ** 2 + t**2) / (1.0 - t) ** 2
    return min((1.0 - t) / t * inv_r2, float(max_weight))


def prefix_guided_velocity(
    velocity: Velocity,
    prefix: Tensor,
    weights: Tensor,
    max_weight: float = DEFAULT_PREFIX_MAX_WEIGHT,
) -> Velocity:
    """``velocity`` with real-time chunking's prefix guidance: ``v + w_rtc(t) * W * (prefix -
    a1_hat)``, the frozen steps of the previous chunk inpainted into the new one.

    This is LeRobot's ``RTCProcessor.denoise_step`` (guided mode) in the paper's time
    convention, written here because the embedded and state priors are not LeRobot policies and
    the default must not import lerobot; ``tests/core/test_guidance.py`` checks the two agree.
    (LeRobot evaluates the velocity before enabling gradients on ``x_t``, so its vector-Jacobian
    product is the identity Jacobian's: the correction is ``W * (prefix - a1_hat)`` itself.)
    ``prefix`` and ``weights`` have the chunk's shape (``weights`` 0 on unconstrained elements); it
    composes with :func:`guided_velocity` (the user's measurement after the prefix) in the same
    Euler step.
    """
    if prefix.shape != weights.shape:
        raise ValueError(f"prefix {tuple(prefix.shape)} and weights {tuple(weights.shape)} differ")
    if not torch.isfinite(prefix).all() or not torch.isfinite(weights).all():
        raise ValueError("the prefix and its weights must be finite")

    def guided(a_t: Tensor, t: float) -> Tensor:
        v = velocity(a_t, t)
        w = prefix_guidance_weight(t, max_weight)
        if w == 0.0:
            return v
        a1_hat = torch.add(a_t, v, alpha=1.0 - t)
        return v + w * weights.to(v) * (prefix.to(v) - a1_hat)

    return guided
