"""Direct: the user's command is executed as is; the VLA is not asked (pure teleoperation)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from assistron.control.blenders.base import register_blender
from assistron.core.flow import Velocity


@register_blender
@dataclass(frozen=True)
class Direct:
    """``u`` on the measured dims, 0 elsewhere. ``uses_policy = False``: the loop executes the
    user's joint velocity directly and never plans a chunk for it."""

    name: ClassVar[str] = "direct"
    label: ClassVar[str] = "Direct"
    uses_policy: ClassVar[bool] = False

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor:
        return torch.where(torch.isfinite(sigma), u, torch.zeros_like(u))
