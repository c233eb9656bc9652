"""Diffusion assistance (Yoneda et al. 2023) for flow matching (paper Appendix, "Discussion on
Diffusion Assistance"): :func:`diffusion_assist` (the math) and :class:`Diffusion` (the blender).

Chunk elements without a user command (pi0.5's latent dims 8..31, the gripper) have no such
prior and start from pure noise, which is what breaks the chunk's structure in the paper's
smoothness table."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from assistron.control.blenders.base import check_command, check_mask, register_blender
from assistron.core.flow import Velocity, check_time, sample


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
    u = check_command(noise, u, "noise")
    commanded = check_mask(mask, noise)
    start = torch.where(commanded, (1.0 - gamma) * u + gamma * noise, noise)
    if gamma == 0.0:
        return start
    steps = max(1, math.floor(gamma * num_steps + 0.5))
    return sample(velocity, start, num_steps=steps, t_start=1.0 - gamma)


@register_blender
@dataclass(frozen=True)
class Diffusion:
    """Start the denoising at ``t' = 1 - gamma`` from the partially noised command."""

    name: ClassVar[str] = "diffusion"
    label: ClassVar[str] = "Diffusion"
    color: ClassVar[str] = "#C44E52"
    uses_policy: ClassVar[bool] = True
    gamma: float = 0.5

    def __post_init__(self) -> None:
        check_time(self.gamma, "gamma")

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor:
        with torch.no_grad():
            return diffusion_assist(
                velocity, noise, u, self.gamma, num_steps, mask=torch.isfinite(sigma)
            )
