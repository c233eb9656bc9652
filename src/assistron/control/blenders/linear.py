"""Linear blending, ``(1 - alpha) a_vla + alpha u`` on the measured dims (paper Sec. 5.2):
:func:`linear_blend` (the math) and :class:`Linear` (the blender)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from assistron.control.blenders.base import check_command, check_mask, register_blender
from assistron.core.flow import Velocity, sample


def check_alpha(alpha: float) -> float:
    """``alpha`` as a float if it lies in [0, 1] (the user's share), else ValueError."""
    if not 0.0 <= float(alpha) <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1]; got {alpha}")
    return float(alpha)


def linear_blend(
    a_vla: Tensor, u: Tensor, alpha: float = 0.5, mask: Tensor | None = None
) -> Tensor:
    """``a = (1 - alpha) a_vla + alpha u`` (the paper's *Linear*), elementwise.

    ``alpha`` in [0, 1] is the user's share of authority. Where ``mask`` is False (no user
    command) the VLA action is kept unchanged.
    """
    check_alpha(alpha)
    u = check_command(a_vla, u, "a_vla")
    keep = check_mask(mask, a_vla)
    blended = (1.0 - alpha) * a_vla + alpha * u
    return torch.where(keep, blended, a_vla)


@register_blender
@dataclass(frozen=True)
class Linear:
    """An unguided VLA sample mixed with the command; ``alpha`` is the user's authority."""

    name: ClassVar[str] = "linear"
    label: ClassVar[str] = "Linear"
    color: ClassVar[str] = "#8172B3"
    uses_policy: ClassVar[bool] = True
    alpha: float = 0.5

    def __post_init__(self) -> None:
        check_alpha(self.alpha)

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor:
        with torch.no_grad():
            vla = sample(velocity, noise, num_steps)
        return linear_blend(vla, u, self.alpha, mask=torch.isfinite(sigma))
