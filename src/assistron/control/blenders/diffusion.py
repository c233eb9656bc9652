"""Diffusion assistance (Yoneda et al. 2023) for flow matching (paper Appendix)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from assistron.control.blenders.base import register_blender
from assistron.control.blenders.blending import diffusion_assist
from assistron.core.flow import Velocity, check_time


@register_blender
@dataclass(frozen=True)
class Diffusion:
    """Start the denoising at ``t' = 1 - gamma`` from the partially noised command."""

    name: ClassVar[str] = "diffusion"
    label: ClassVar[str] = "Diffusion"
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
