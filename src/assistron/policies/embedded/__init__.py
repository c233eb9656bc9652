"""Embedded flow-matching action-chunk policy: the default, CPU-sized stand-in for pi0.5.

lerobot-like split: :mod:`.config` (dataclasses), :mod:`.model` (network), :mod:`.processor`
(normalization, padding, image/state preprocessing), :mod:`.text` (all-MiniLM-L6-v2 instruction
encoder), :mod:`.policy` (the inference object and its checkpoints).
"""

from assistron.policies.embedded.config import ActionLayout, EmbeddedPolicyConfig, tiny_config
from assistron.policies.embedded.model import EmbeddedFlowModel, ObsFeatures, count_parameters
from assistron.policies.embedded.policy import (
    DEFAULT_CHECKPOINT,
    EmbeddedPolicy,
    load_checkpoint,
    save_checkpoint,
)
from assistron.policies.embedded.processor import EmbeddedProcessor, QuantileStats
from assistron.policies.embedded.text import TextEncoder, shared_text_encoder

__all__ = [
    "DEFAULT_CHECKPOINT",
    "ActionLayout",
    "EmbeddedFlowModel",
    "EmbeddedPolicy",
    "EmbeddedPolicyConfig",
    "EmbeddedProcessor",
    "ObsFeatures",
    "QuantileStats",
    "TextEncoder",
    "count_parameters",
    "load_checkpoint",
    "save_checkpoint",
    "shared_text_encoder",
    "tiny_config",
]
