"""Linear blending: ``(1 - alpha) a_vla + alpha u`` on the measured dims (paper Sec. 5.2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from assistron.control.blenders.base import register_blender
from assistron.control.blenders.blending import linear_blend
from assistron.core.flow import Velocity, sample


@register_blender
@dataclass(frozen=True)
class Linear:
    """An unguided VLA sample mixed with the command; ``alpha`` is the user's authority."""

    name: ClassVar[str] = "linear"
    label: ClassVar[str] = "Linear"
    uses_policy: ClassVar[bool] = True
    alpha: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 <= float(self.alpha) <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1]; got {self.alpha}")

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor:
        with torch.no_grad():
            vla = sample(velocity, noise, num_steps)
        return linear_blend(vla, u, self.alpha, mask=torch.isfinite(sigma))
