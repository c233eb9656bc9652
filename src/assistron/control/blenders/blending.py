"""The policy-blending baselines the paper compares against (Sec. 5.2, Appendix "Discussion on
Diffusion Assistance").

* :func:`direct` executes the user's command (pure teleoperation).
* :func:`linear_blend` mixes a VLA sample and the command: ``a = (1 - alpha) a_vla + alpha u``.
* :func:`diffusion_assist` (Yoneda et al. 2023, for flow matching): start the denoising at
  ``t' = 1 - gamma`` from ``a_t' = (1 - gamma) u + gamma eps``. Chunk elements without a user
  command (pi0.5's latent dims 8..31, the gripper) have no such prior and start from pure noise,
  which is what breaks the chunk's structure in the paper's smoothness table.

The posterior blending of Assistron itself is :func:`assistron.core.guidance.guided_sample`.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from assistron.core.flow import Velocity, check_time, sample


def _check_pair(a: Tensor, u: Tensor, name_a: str) -> Tensor:
    u = torch.as_tensor(u, dtype=a.dtype, device=a.device)
    if u.shape != a.shape and u.shape != a.shape[1:]:
        raise ValueError(
            f"u has shape {tuple(u.shape)} but {name_a} has shape {tuple(a.shape)}; "
            "pass one value per chunk element"
        )
    if not torch.isfinite(u).all():
        raise ValueError("u contains NaN or Inf; use a mask for elements without a command")
    return u


def _check_mask(mask: Tensor | None, ref: Tensor) -> Tensor:
    if mask is None:
        return torch.ones(ref.shape, dtype=torch.bool, device=ref.device)
    mask = torch.as_tensor(mask, dtype=torch.bool, device=ref.device)
    if mask.shape != ref.shape and mask.shape != ref.shape[1:]:
        raise ValueError(
            f"mask has shape {tuple(mask.shape)} but the chunk has shape {tuple(ref.shape)}"
        )
    return mask


def direct(u: Tensor) -> Tensor:
    """Pure teleoperation: execute the user's command as is (the paper's *Direct*)."""
    u = torch.as_tensor(u)
    if not torch.isfinite(u).all():
        raise ValueError("u contains NaN or Inf")
    return u.clone()


def linear_blend(
    a_vla: Tensor, u: Tensor, alpha: float = 0.5, mask: Tensor | None = None
) -> Tensor:
    """``a = (1 - alpha) a_vla + alpha u`` (the paper's *Linear*), elementwise.

    ``alpha`` in [0, 1] is the user's share of authority. Where ``mask`` is False (no user
    command) the VLA action is kept unchanged.
    """
    if not 0.0 <= float(alpha) <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1]; got {alpha}")
    u = _check_pair(a_vla, u, "a_vla")
    keep = _check_mask(mask, a_vla)
    blended = (1.0 - alpha) * a_vla + alpha * u
    return torch.where(keep, blended, a_vla)


def diffusion_assist(
    velocity: Velocity,
    noise: Tensor,
    u: Tensor,
    gamma: float = 0.5,
    num_steps: int = 10,
    mask: Tensor | None = None,
) -> Tensor:
    """Diffusion assistance for flow matching (Appendix, Fig. diffassist).

    Starts at ``t' = 1 - gamma`` from ``a_t' = (1 - gamma) u + gamma eps`` on the commanded
    elements (``mask`` True) and from pure noise ``eps`` elsewhere, then integrates the
    unguided flow to ``t = 1``. The step size matches a ``num_steps`` grid over [0, 1]: the
    remaining interval gets ``max(1, round(gamma * num_steps))`` Euler steps. ``gamma = 0``
    executes ``u`` (and returns the noise on unmasked elements, which nothing denoised).
    """
    gamma = check_time(gamma, "gamma")
    u = _check_pair(noise, u, "noise")
    commanded = _check_mask(mask, noise)
    start = torch.where(commanded, (1.0 - gamma) * u + gamma * noise, noise)
    if gamma == 0.0:
        return start
    steps = max(1, math.floor(gamma * num_steps + 0.5))
    return sample(velocity, start, num_steps=steps, t_start=1.0 - gamma)
