"""Posterior blending: Assistron's guided denoising (paper Sec. 4, Eq. guidance3)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from torch import Tensor

from assistron.control.blenders.base import Guide, register_blender
from assistron.core.flow import Velocity
from assistron.core.guidance import (
    Jacobian,
    Measurement,
    guidance_weight,
    guided_sample,
    guided_velocity,
    resolve_max_weight,
)


@register_blender
@dataclass(frozen=True)
class Posterior:
    """``v + g`` with the posterior guidance term; ``jacobian`` identity (paper) or exact VJP."""

    name: ClassVar[str] = "posterior"
    label: ClassVar[str] = "Posterior"
    color: ClassVar[str] = "#55A868"
    uses_policy: ClassVar[bool] = True
    jacobian: Jacobian = "identity"
    max_weight: float | None = None
    prior_std: float = 1.0

    def __post_init__(self) -> None:
        if self.jacobian not in ("identity", "vjp"):
            raise ValueError(f"jacobian must be 'identity' or 'vjp'; got {self.jacobian!r}")
        guidance_weight(0.5, resolve_max_weight(self.jacobian, self.max_weight))  # > 0 or inf
        if not (math.isfinite(self.prior_std) and self.prior_std > 0):
            raise ValueError(f"prior_std must be a positive number; got {self.prior_std}")

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor:
        return guided_sample(
            velocity, noise, u, sigma, num_steps, self.jacobian, self.max_weight, self.prior_std
        )

    def denoiser(self, u: Tensor, sigma: Tensor) -> Guide:
        """``v -> v + g`` (:func:`assistron.core.guidance.guided_velocity`) with the measurement
        ``u``, ``sigma``, for a backend's own denoising loop."""
        measurement = Measurement.make(u, sigma)

        def guide(velocity: Velocity) -> Velocity:
            return guided_velocity(
                velocity, measurement, None, self.jacobian, self.max_weight, self.prior_std
            )

        return guide
