"""Configuration of the privileged-state flow-matching prior (an upper bound, not a VLA)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from assistron.core.interfaces import ActionLayout
from assistron.errors import ConfigError
from assistron.policies.flow_base import FlowConfigMixin
from assistron.sim.objects import state_row_names

CHECKPOINT_FORMAT = "assistron.policies.state"
CHECKPOINT_VERSION = 1

NUM_OBJECTS = len(state_row_names())
"""Rows of the env's ``object_poses``: the registered objects' (``assistron.sim.objects``; the
table's grape, avocado, marker, toothpaste, drawer handle)."""

PROPRIO_DIM = 8
"""7 joint angles (rad) + measured gripper closure (0 open .. 1 closed)."""

TCP_DIM = 9
"""TCP position (3, base frame) + the first two columns of its rotation matrix (6)."""

OBJECT_FEATURE_DIM = 13
"""Per object: present flag, position (3, base frame), position relative to the TCP (3, base
axes), the first two columns of its rotation matrix (6: yaw as well as tilt, sign-free)."""


@dataclass(frozen=True)
class StatePriorConfig(FlowConfigMixin):
    """Hyper-parameters of :class:`~assistron.policies.state.model.StateFlowModel`.

    PRIVILEGED: the prior sees the simulator's object poses, which no real VLA sees; it is the
    upper rung of the prior-quality ladder, never a vision-language-action model.

    Conditioning (encoded once per chunk): the :data:`PROPRIO_DIM` proprioceptive state, the TCP
    pose from forward kinematics and :data:`OBJECT_FEATURE_DIM` features per object (positions
    relative to the TCP and to the robot base, rotation as two matrix columns, a present flag),
    quantile-normalized, plus the instruction's all-MiniLM-L6-v2 embedding projected to
    ``text_hidden``. Action model: ``depth`` residual MLP blocks of width ``width`` over the
    flattened executed part of the chunk (``horizon x executed_dims``), adaLN-zero modulated by
    the flow time and the observation embedding. The padded dims (``executed_dims..action_dim``)
    are trained on zeros (the embedded policy's ``pad_mode="zeros"``); their velocity is the
    exact one of that Dirac target, ``v = -a_t / (1 - t)``, so they end at exactly 0.
    """

    _kind = "state-prior"

    layout: ActionLayout = field(default_factory=ActionLayout)
    num_objects: int = NUM_OBJECTS
    text_dim: int = 384
    text_hidden: int = 64
    width: int = 256
    depth: int = 4
    mlp_ratio: float = 2.0
    time_embed_dim: int = 64
    feature_clip: float = 5.0
    min_period: float = 4e-3
    max_period: float = 4.0

    def __post_init__(self) -> None:
        if self.num_objects != NUM_OBJECTS:
            raise ConfigError(
                f"num_objects must be {NUM_OBJECTS} (the env's object_poses rows); got "
                f"{self.num_objects}"
            )
        for name in ("text_dim", "text_hidden", "width", "depth", "time_embed_dim"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.time_embed_dim % 2:
            raise ConfigError(f"time_embed_dim must be even; got {self.time_embed_dim}")
        if not (self.mlp_ratio > 0 and self.feature_clip > 0):
            raise ConfigError("mlp_ratio and feature_clip must be positive")

    @property
    def feature_dim(self) -> int:
        """Length of the observation feature vector (before the instruction)."""
        return PROPRIO_DIM + TCP_DIM + self.num_objects * OBJECT_FEATURE_DIM

    @property
    def chunk_dim(self) -> int:
        """Flattened executed chunk the network models: ``horizon * executed_dims``."""
        return self.layout.horizon * self.layout.executed_dims


def tiny_state_config(**overrides: Any) -> StatePriorConfig:
    """A very small configuration for tests and smoke runs."""
    base: dict[str, Any] = {"text_hidden": 16, "width": 32, "depth": 1, "time_embed_dim": 16}
    base.update(overrides)
    return StatePriorConfig(**base)
