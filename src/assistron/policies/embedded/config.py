"""Configuration of the embedded flow-matching policy (the default stand-in for pi0.5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from assistron.core.interfaces import ActionLayout
from assistron.errors import ConfigError
from assistron.policies.flow_base import FlowConfigMixin

PadMode = Literal["zeros", "latent"]

CHECKPOINT_FORMAT = "assistron.policies.embedded"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class EmbeddedPolicyConfig(FlowConfigMixin):
    """Hyper-parameters of :class:`~assistron.policies.embedded.model.EmbeddedFlowModel`.

    Prefix (cached once per observation, like pi0's KV cache): two camera images downscaled to
    ``image_size`` and encoded by a small conv trunk into ``(image_size/16)^2`` tokens each, one
    state token and one instruction token (all-MiniLM-L6-v2 embedding). Action expert: a
    ``depth``-layer transformer of width ``width`` over the ``horizon`` action tokens, with
    adaLN-zero time/global conditioning and attention to [prefix; action] tokens (pi0's
    blockwise-causal mask: the prefix never attends to actions).

    ``pad_mode`` sets the training target of the padded dims ``executed_dims..action_dim``:
    ``"zeros"`` as openpi pads DROID actions, or ``"latent"``: a fixed random orthonormal
    mixing of the executed dims (seeded by ``latent_seed``), a structured latent coupled with the
    executed dims as the paper describes pi0.5's extra dims (Appendix "Discussion on Diffusion
    Assistance").
    """

    _tuple_fields = ("cameras", "vision_channels")

    layout: ActionLayout = field(default_factory=ActionLayout)
    state_dim: int = 8
    image_size: int = 64
    cameras: tuple[str, ...] = ("exterior", "wrist")
    vision_channels: tuple[int, ...] = (16, 32, 48, 96)
    text_dim: int = 384
    width: int = 128
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 2.0
    time_embed_dim: int = 128
    pad_mode: PadMode = "zeros"
    latent_seed: int = 0
    min_period: float = 4e-3
    max_period: float = 4.0

    def __post_init__(self) -> None:
        if self.image_size % 16 != 0 or self.image_size < 32:
            raise ConfigError(
                f"image_size must be a multiple of 16 and >= 32; got {self.image_size}"
            )
        if len(self.vision_channels) != 4:
            raise ConfigError("vision_channels must list the 4 stride-2 stages of the conv trunk")
        if self.width % self.heads != 0:
            raise ConfigError(f"width {self.width} must be divisible by heads {self.heads}")
        if self.pad_mode not in ("zeros", "latent"):
            raise ConfigError(f"pad_mode must be 'zeros' or 'latent'; got {self.pad_mode!r}")
        if not self.cameras:
            raise ConfigError("at least one camera is needed")

    @property
    def tokens_per_camera(self) -> int:
        """Vision tokens per camera: the trunk downsamples by 16."""
        return (self.image_size // 16) ** 2


def tiny_config(**overrides: Any) -> EmbeddedPolicyConfig:
    """A very small configuration for tests and smoke runs (32x32 images, width 32, depth 1)."""
    base: dict[str, Any] = {
        "image_size": 32,
        "vision_channels": (8, 8, 16, 16),
        "width": 32,
        "depth": 1,
        "heads": 2,
        "time_embed_dim": 32,
    }
    base.update(overrides)
    return EmbeddedPolicyConfig(**base)
