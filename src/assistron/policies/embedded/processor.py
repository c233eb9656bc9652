"""Processor of the embedded policy: normalization, padding, image and state preprocessing.

Quantile normalization as in openpi: each executed action dim and each state dim is mapped
affinely so that its 1% / 99% quantiles land on -1 / +1. Guidance works in this normalized
space (docs/architecture.md), so :meth:`EmbeddedProcessor.normalize_measurement` maps a user
command ``u`` and its variance ``Sigma_u`` (in rad/s, (rad/s)^2) into it; padded dims get
``Sigma_u = inf`` (not measured).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.core.measurement import normalized_measurement
from assistron.policies.embedded.config import ActionLayout, EmbeddedPolicyConfig
from assistron.policies.flow_base import FlowProcessor

MIN_RANGE = 1e-3
"""Smallest q99 - q01 used: a (near-)constant dim is scaled as if its range were this."""


@dataclass
class QuantileStats:
    """Per-dimension statistics of a signal: ``q01``, ``q99`` (used), ``mean``, ``std`` (logged)."""

    q01: Tensor
    q99: Tensor
    mean: Tensor
    std: Tensor

    @classmethod
    def from_data(cls, x: np.ndarray | Tensor) -> QuantileStats:
        """Statistics over the rows of ``x`` (N, d)."""
        t = torch.as_tensor(np.asarray(x, dtype=np.float64))
        if t.ndim != 2 or t.shape[0] == 0:
            raise ValueError(f"statistics need a non-empty (N, d) array; got {tuple(t.shape)}")
        q = torch.quantile(t, torch.tensor([0.01, 0.99], dtype=t.dtype), dim=0)
        return cls(q01=q[0].float(), q99=q[1].float(), mean=t.mean(0).float(), std=t.std(0).float())

    @classmethod
    def identity(cls, dim: int) -> QuantileStats:
        """Statistics for which normalization is the identity (q01=-1, q99=+1)."""
        return cls(-torch.ones(dim), torch.ones(dim), torch.zeros(dim), torch.ones(dim))

    @property
    def dim(self) -> int:
        """Number of dimensions."""
        return int(self.q01.shape[0])

    @property
    def scale(self) -> Tensor:
        """``d x_norm / d x = 2 / (q99 - q01)`` per dim (range floored at :data:`MIN_RANGE`)."""
        return 2.0 / (self.q99 - self.q01).clamp_min(MIN_RANGE)

    def normalize(self, x: Tensor) -> Tensor:
        """``2 (x - q01) / (q99 - q01) - 1`` over the last axis."""
        return (x - self.q01.to(x)) * self.scale.to(x) - 1.0

    def unnormalize(self, x: Tensor) -> Tensor:
        """Inverse of :meth:`normalize`."""
        return (x + 1.0) / self.scale.to(x) + self.q01.to(x)

    def to_dict(self) -> dict[str, Tensor]:
        """Tensors for a checkpoint."""
        return {"q01": self.q01, "q99": self.q99, "mean": self.mean, "std": self.std}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> QuantileStats:
        """Inverse of :meth:`to_dict`."""
        return cls(
            *(torch.as_tensor(d[k], dtype=torch.float32) for k in ("q01", "q99", "mean", "std"))
        )


def latent_mixing(layout: ActionLayout, seed: int) -> Tensor:
    """Fixed (executed_dims, action_dim - executed_dims) matrix with orthonormal rows.

    ``pad_mode="latent"`` trains the padded dims on ``d = a_exec @ W``: a structured latent that
    is a deterministic function of the executed dims (paper, "Discussion on Diffusion Assistance").
    """
    n_exec, n_pad = layout.executed_dims, layout.action_dim - layout.executed_dims
    if n_pad == 0:
        return torch.zeros(n_exec, 0)
    g = torch.Generator().manual_seed(seed)
    m = torch.randn(max(n_pad, n_exec), min(n_pad, n_exec), generator=g, dtype=torch.float64)
    q, _ = torch.linalg.qr(m)  # orthonormal columns
    w = q.T if n_pad >= n_exec else q  # (n_exec, n_pad)
    return w.float().contiguous()


def _to_tensor(x: Any, name: str) -> Tensor:
    if isinstance(x, Tensor):
        return x
    try:
        return torch.as_tensor(np.asarray(x))
    except Exception as exc:  # pragma: no cover - defensive
        raise ValueError(f"{name} must be array-like; got {type(x).__name__}") from exc


class EmbeddedProcessor(FlowProcessor):
    """Normalization + image/state/action preprocessing of the embedded policy (the action
    statistics, ``normalize`` and ``unnormalize``: :class:`~.flow_base.FlowProcessor`).

    Args:
        config: the policy configuration.
        action_stats: quantile statistics of the executed action dims (executed_dims,).
        state_stats: quantile statistics of the state (state_dim,).
        image_hw: the camera resolution the policy was trained on; other resolutions are refused.
    """

    def __init__(
        self,
        config: EmbeddedPolicyConfig,
        action_stats: QuantileStats | None = None,
        state_stats: QuantileStats | None = None,
        image_hw: tuple[int, int] | None = (224, 224),
    ) -> None:
        executed = config.layout.executed_dims
        super().__init__(config, action_stats or QuantileStats.identity(executed))
        self.state_stats = state_stats or QuantileStats.identity(config.state_dim)
        if self.state_stats.dim != config.state_dim:
            raise ValueError(
                f"state statistics have {self.state_stats.dim} dims, expected {config.state_dim}"
            )
        self.image_hw = tuple(image_hw) if image_hw is not None else None
        self.latent = latent_mixing(self.layout, config.latent_seed)

    # ----------------------------------------------------------------- actions
    def pad(self, actions_norm: Tensor) -> Tensor:
        """Normalized executed actions (..., 8) -> model target (..., D) per ``pad_mode``."""
        if self.config.pad_mode != "latent":
            return super().pad(actions_norm)
        return torch.cat([actions_norm, actions_norm @ self.latent.to(actions_norm)], dim=-1)

    def normalize_measurement(
        self, u: Tensor | np.ndarray, sigma_u: float | Tensor | np.ndarray
    ) -> tuple[Tensor, Tensor]:
        """User command ``u`` and variance ``Sigma_u`` (robot units) -> normalized chunk space.

        ``u``: (8,) one command repeated over the horizon (paper Sec. 4) or (H, 8).
        ``sigma_u``: scalar, (8,) or (H, 8) variances in (robot units)^2, ``inf`` = unmeasured.
        Returns ``(u_n, sigma_n)`` of shape (H, D): ``sigma_n = sigma_u * scale^2``, padded dims
        ``inf``, so :func:`assistron.core.guidance.guided_sample` can use them directly.
        """
        h, d, e = self.layout.horizon, self.layout.action_dim, self.layout.executed_dims
        u_t = _to_tensor(u, "u").float()
        if u_t.shape == (e,):
            u_t = u_t.expand(h, e)
        if u_t.shape != (h, e):
            raise ValueError(f"u must have shape ({e},) or ({h}, {e}); got {tuple(u_t.shape)}")
        s = torch.as_tensor(np.asarray(sigma_u, dtype=np.float32)).float()
        s = s.expand(h, e) if s.ndim <= 1 else s
        if s.shape != (h, e):
            raise ValueError(f"sigma_u must be scalar, ({e},) or ({h}, {e}); got {tuple(s.shape)}")
        u_n, sigma_n = normalized_measurement(u_t, s, self.action_stats, d)
        return u_n.float(), sigma_n.float()

    # ------------------------------------------------------------ observations
    def preprocess_images(self, image: Any, name: str) -> Tensor:
        """uint8 (H, W, 3) or (B, H, W, 3) camera frames -> float (B, 3, s, s) in [-1, 1]."""
        img = _to_tensor(image, name)
        if img.ndim == 3:
            img = img[None]
        if img.ndim != 4 or img.shape[-1] != 3:
            raise ValueError(
                f"{name} must be an (H, W, 3) or (B, H, W, 3) RGB image; got shape "
                f"{tuple(img.shape)} (pass the camera frame as height x width x 3 uint8)"
            )
        if not self.accepts(tuple(img.shape[1:3])):
            raise ValueError(
                f"{name} is {tuple(img.shape[1:3])} pixels but this policy was trained on "
                f"{self.image_hw}; render the cameras at {self.image_hw[0]}x{self.image_hw[1]} "
                f"(or square, {self.config.image_size} to {min(self.image_hw)} pixels) or "
                "re-train the policy on this resolution"
            )
        if img.dtype == torch.uint8:
            x = img.float() / 255.0
        elif img.is_floating_point():
            x = img.float()
            if x.numel() and (x.min() < 0.0 or x.max() > 1.0):
                raise ValueError(f"float images ({name}) must lie in [0, 1]; or pass uint8")
        else:
            raise ValueError(f"{name} must be uint8 (or float in [0, 1]); got {img.dtype}")
        x = x.permute(0, 3, 1, 2)
        size = self.config.image_size
        if x.shape[-2:] != (size, size):
            x = torch.nn.functional.interpolate(
                x, size=(size, size), mode="bilinear", antialias=True, align_corners=False
            )
        return x * 2.0 - 1.0

    def accepts(self, hw: tuple[int, ...]) -> bool:
        """Whether frames of ``hw`` pixels can go in: the training frames' size, or a square
        frame between the network's input size and it (a camera rendered for this consumer,
        downsampled below like the training frames were)."""
        if self.image_hw is None or tuple(hw) == self.image_hw:
            return True
        h, w = hw
        return h == w and self.config.image_size <= h <= min(self.image_hw)

    def state_from_observation(self, observation: Mapping[str, Any]) -> Tensor:
        """(B, 8) raw state from ``joint_position`` (7) + ``gripper_position`` (1), or ``state``."""
        if "state" in observation:
            s = _to_tensor(observation["state"], "state").float()
        elif "observation.state" in observation:
            s = _to_tensor(observation["observation.state"], "observation.state").float()
        else:
            missing = [k for k in ("joint_position", "gripper_position") if k not in observation]
            if missing:
                raise ValueError(
                    f"observation lacks {missing}: pass the env observation (joint_position, "
                    "gripper_position) or a combined 'state' of 8 values"
                )
            j = _to_tensor(observation["joint_position"], "joint_position").float()
            g = _to_tensor(observation["gripper_position"], "gripper_position").float()
            if g.ndim == j.ndim - 1:
                g = g[..., None]
            s = torch.cat([j, g], dim=-1)
        if s.ndim == 1:
            s = s[None]
        if s.shape[-1] != self.config.state_dim:
            raise ValueError(
                f"state must have {self.config.state_dim} values (7 joints + gripper); got "
                f"{tuple(s.shape)}"
            )
        if not torch.isfinite(s).all():
            raise ValueError("state contains NaN or Inf; check the robot's joint readings")
        return s

    def image_from_observation(self, observation: Mapping[str, Any], camera: str) -> Any:
        """The raw frame of ``camera`` from an env observation or a dataset frame."""
        for key in (f"{camera}_image", f"observation.images.{camera}", camera):
            if key in observation:
                return observation[key]
        raise ValueError(
            f"observation lacks the {camera!r} camera: expected key '{camera}_image' "
            f"(env) or 'observation.images.{camera}' (dataset); got {sorted(observation)}"
        )

    # ----------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to rebuild the processor (stored in the checkpoint)."""
        return {
            "action_stats": self.action_stats.to_dict(),
            "state_stats": self.state_stats.to_dict(),
            "image_hw": list(self.image_hw) if self.image_hw is not None else None,
            "latent": self.latent,
        }

    @classmethod
    def from_state_dict(
        cls, config: EmbeddedPolicyConfig, d: Mapping[str, Any]
    ) -> EmbeddedProcessor:
        """Inverse of :meth:`state_dict`."""
        hw = d.get("image_hw")
        proc = cls(
            config,
            QuantileStats.from_dict(d["action_stats"]),
            QuantileStats.from_dict(d["state_stats"]),
            tuple(hw) if hw is not None else None,
        )
        if "latent" in d:
            proc.latent = torch.as_tensor(d["latent"], dtype=torch.float32)
        return proc
