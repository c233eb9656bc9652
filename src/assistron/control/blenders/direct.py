"""Direct, the user's command executed as is and the VLA not asked (pure teleoperation):
:func:`direct` (the math) and :class:`Direct` (the blender)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from assistron.control.blenders.base import register_blender
from assistron.core.flow import Velocity


def direct(u: Tensor) -> Tensor:
    """Pure teleoperation: execute the user's command as is (the paper's *Direct*)."""
    u = torch.as_tensor(u)
    if not torch.isfinite(u).all():
        raise ValueError("u contains NaN or Inf")
    return u.clone()


@register_blender
@dataclass(frozen=True)
class Direct:
    """``u`` on the measured dims, 0 elsewhere. ``uses_policy = False``: the loop executes the
    user's joint velocity directly and never plans a chunk for it."""

    name: ClassVar[str] = "direct"
    label: ClassVar[str] = "Direct"
    color: ClassVar[str] = "#4C72B0"
    uses_policy: ClassVar[bool] = False

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor:
        return torch.where(torch.isfinite(sigma), u, torch.zeros_like(u))
