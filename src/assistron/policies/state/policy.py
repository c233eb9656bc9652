"""The privileged-state prior: processor + model + instruction encoder, and its checkpoints.

PRIVILEGED (rung (c) of the prior-quality ladder): conditioned on the simulator's object poses
and the robot's proprioception, with the sub-task given as language. It is an upper bound on
what a prior can know about the scene, not a vision-language-action model, and it runs only
where ``object_poses`` is in the observation (the simulated cell)::

    policy = StatePriorPolicy.load()                 # the shipped checkpoint
    chunk = policy.plan(ChunkRequest(obs, "open the drawer"))   # (15, 8) rad/s + gripper

It is a :class:`~assistron.core.interfaces.ChunkPolicy` through
:class:`~assistron.policies.flow_base.FlowPolicy` (what it shares with the embedded policy),
with the embedded policy's action layout (15 x 32, 8 executed, zeros in the padded dims), so
the loop, every blender and the experiments use it unchanged (``--policy state`` or
``state:PATH``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.core.interfaces import ActionLayout
from assistron.errors import ConfigError
from assistron.policies import flow_base
from assistron.policies.embedded.processor import QuantileStats
from assistron.policies.embedded.text import TEXT_EMBED_DIM, TEXT_ENCODER_NAME, TextEncoder
from assistron.policies.flow_base import DROID_LAYOUT, FlowPolicy, FlowProcessor
from assistron.policies.registry import register_backend
from assistron.policies.state.config import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    StatePriorConfig,
)
from assistron.policies.state.features import object_slice, present_columns, raw_features
from assistron.policies.state.model import StateFeatures, StateFlowModel, model_parameter_count

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "state_prior.pt"
"""The shipped privileged-state prior."""

_TRAIN_HINT = (
    "train one with `python benchmarks/state_prior.py` (or assistron.policies.state."
    "train_state_prior) or pass the path of an existing state-prior checkpoint (state:PATH)"
)

_CONFIG_LIMITS: dict[str, int] = {
    "num_objects": 64,
    "text_dim": 4096,
    "text_hidden": 4096,
    "width": 8192,
    "depth": 64,
    "time_embed_dim": 8192,
    "horizon": 1024,
    "action_dim": 1024,
    "executed_dims": 1024,
}
"""Largest sizes a checkpoint's config may declare (refused before a network is built)."""


class StatePriorProcessor(FlowProcessor):
    """Quantile normalization of actions (executed dims, :class:`~.flow_base.FlowProcessor`:
    zeros in the padded dims) and of the observation features.

    ``feature_stats`` covers the raw feature vector of :func:`raw_features`; an absent object's
    features are set to 0 after normalization (its present flag to -1), and every normalized
    feature is clipped to ``+-config.feature_clip`` (out-of-range poses stay bounded).
    """

    def __init__(
        self,
        config: StatePriorConfig,
        action_stats: QuantileStats | None = None,
        feature_stats: QuantileStats | None = None,
    ) -> None:
        executed = config.layout.executed_dims
        super().__init__(config, action_stats or QuantileStats.identity(executed))
        self.feature_stats = feature_stats or QuantileStats.identity(config.feature_dim)
        if self.feature_stats.dim != config.feature_dim:
            raise ValueError(
                f"feature statistics have {self.feature_stats.dim} dims, expected "
                f"{config.feature_dim}; recompute them on the training data"
            )

    @classmethod
    def from_data(
        cls, config: StatePriorConfig, actions: np.ndarray, features: np.ndarray
    ) -> StatePriorProcessor:
        """Statistics from training actions (N, 8) and raw features (N, F); an object's
        columns use only the frames where it is present, present flags map 0 / 1 to -1 / +1."""
        stats = QuantileStats.from_data(features)
        flags = present_columns()
        for k, col in enumerate(flags):
            cols = slice(col + 1, object_slice(k).stop)
            rows = features[:, col] > 0.5
            if rows.any():
                sub = QuantileStats.from_data(features[rows][:, cols])
                for name in ("q01", "q99", "mean", "std"):
                    getattr(stats, name)[cols] = getattr(sub, name)
        stats.q01[flags], stats.q99[flags] = 0.0, 1.0
        return cls(config, QuantileStats.from_data(actions), stats)

    def normalize_features(self, raw: Tensor | np.ndarray) -> Tensor:
        """Raw features (B, F) -> normalized, absent objects zeroed, clipped."""
        x = torch.as_tensor(np.asarray(raw, np.float32))
        y = self.feature_stats.normalize(x)
        for k, col in enumerate(present_columns()):
            absent = x[:, col] < 0.5
            y[absent, col + 1 : object_slice(k).stop] = 0.0
        clip = self.config.feature_clip
        return y.clamp(-clip, clip)

    def features_from_observation(self, observation: Mapping[str, Any]) -> Tensor:
        """Normalized features (B, F) of an env observation (or a batch of them)."""
        missing = [
            k
            for k in ("joint_position", "gripper_position", "object_poses")
            if k not in observation
        ]
        if missing:
            raise ValueError(
                f"observation lacks {missing}: the privileged-state prior reads joint_position, "
                "gripper_position and the simulator's object_poses (5, 7); it runs only on an "
                "observation of the simulated cell (assistron.sim), not on camera images alone"
            )
        raw, _ = raw_features(
            observation["joint_position"],
            observation["gripper_position"],
            observation["object_poses"],
        )
        return self.normalize_features(raw)

    def state_dict(self) -> dict[str, Any]:
        """Statistics for the checkpoint."""
        return {
            "action_stats": self.action_stats.to_dict(),
            "feature_stats": self.feature_stats.to_dict(),
        }

    @classmethod
    def from_state_dict(cls, config: StatePriorConfig, d: Mapping[str, Any]) -> StatePriorProcessor:
        """Inverse of :meth:`state_dict`."""
        return cls(
            config,
            QuantileStats.from_dict(d["action_stats"]),
            QuantileStats.from_dict(d["feature_stats"]),
        )


class StatePriorPolicy(FlowPolicy):
    """PRIVILEGED-state flow-matching action-chunk prior (object poses + proprioception + the
    sub-task as language): an upper bound on the prior, not a VLA.

    Args:
        config: network/layout configuration.
        processor: normalization statistics (identity if omitted).
        model: the network (freshly initialised if omitted).
        text_encoder: the instruction encoder; default the shared all-MiniLM-L6-v2 one.
    """

    privileged = True
    """Reads the simulator's object poses (``observation["object_poses"]``)."""

    config_cls = StatePriorConfig
    processor_cls = StatePriorProcessor
    model_cls = StateFlowModel
    checkpoint_format = CHECKPOINT_FORMAT
    checkpoint_version = CHECKPOINT_VERSION
    kind = "state-prior"
    train_hint = _TRAIN_HINT

    config: StatePriorConfig
    processor: StatePriorProcessor
    model: StateFlowModel

    @property
    def measurement_normalizer(self) -> QuantileStats:
        """The action statistics that map the user's command into the chunk space."""
        return self.processor.action_stats

    observation_keys = ("joint_position", "gripper_position", "object_poses")
    """What :meth:`encode` reads of an env observation (no camera)."""

    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> StateFeatures:
        """Encoded observation (or batch): env keys ``joint_position`` (7,), ``gripper_position``
        (1,) and the privileged ``object_poses`` (5, 7); the instruction from ``prompt`` or
        ``observation["prompt"]``."""
        prompt = self.instruction(observation, prompt)
        feats = self.processor.features_from_observation(observation)
        text = self.embed_batch(prompt, feats.shape[0])
        with torch.no_grad():
            return self.model.encode(feats, text)

    # ----------------------------------------------------------- checkpoints
    def checkpoint_header(self) -> dict[str, Any]:
        """Format, version and the privileged flag."""
        return {**super().checkpoint_header(), "privileged": True}

    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        expected_layout: ActionLayout | None = DROID_LAYOUT,
        text_encoder: TextEncoder | None = None,
    ) -> StatePriorPolicy:
        """Load a checkpoint for inference (eval mode, frozen weights); ``expected_layout``:
        the layout the caller executes (None accepts any)."""
        source = path if path is not None else DEFAULT_CHECKPOINT
        ckpt = load_state_checkpoint(source, expected_layout)
        return cls.from_checkpoint(ckpt, text_encoder, str(source)).eval_mode()

    @classmethod
    def refuse_format(cls, path: Path, ckpt: Any) -> None:
        """An embedded-policy file is named as such; any other as not a state prior."""
        if isinstance(ckpt, dict) and ckpt.get("format") == "assistron.policies.embedded":
            raise ConfigError(
                f"{path} is an embedded (vision) policy checkpoint, not a privileged-state "
                f"prior: load it with --policy embedded:{path}, or {_TRAIN_HINT}"
            )
        super().refuse_format(path, ckpt)

    @classmethod
    def check_contents(cls, ckpt: Mapping[str, Any], source: str) -> StatePriorConfig:
        """Validate every part of a checkpoint dict against its config; return the config."""
        values = flow_base.config_values(ckpt["config"], source, _TRAIN_HINT)
        flow_base.check_config_values(
            values.items(), StatePriorConfig, _CONFIG_LIMITS, source, _TRAIN_HINT
        )
        config = flow_base.build_config(StatePriorConfig, ckpt["config"], source, _TRAIN_HINT)
        flow_base.check_layout_record(ckpt, config.layout, source, _TRAIN_HINT)
        name = ckpt.get("text_encoder")
        if name is not None and name != TEXT_ENCODER_NAME:
            raise ConfigError(
                f"{source} was trained with the instruction encoder {name!r}; this assistron has "
                f"{TEXT_ENCODER_NAME!r}: re-train"
            )
        if config.text_dim != TEXT_EMBED_DIM:
            raise ConfigError(
                f"{source}: config.text_dim is {config.text_dim} but {TEXT_ENCODER_NAME} embeds "
                f"in {TEXT_EMBED_DIM} dims; the file is inconsistent: {_TRAIN_HINT}"
            )
        proc = flow_base.check_records(ckpt, source, _TRAIN_HINT)
        lay = config.layout
        flow_base.check_stats(proc.get("action_stats"), lay.executed_dims, "action_stats", source)
        flow_base.check_stats(
            proc.get("feature_stats"), config.feature_dim, "feature_stats", source
        )
        needed = model_parameter_count(config)
        flow_base.check_weights(ckpt["model"], needed, source, _TRAIN_HINT, exact=True)
        return config


def load_state_checkpoint(
    path: str | Path, expected_layout: ActionLayout | None = DROID_LAYOUT
) -> dict[str, Any]:
    """Read and validate a state-prior checkpoint (dict); errors name the fix
    (:meth:`~assistron.policies.flow_base.FlowPolicy.read_checkpoint`).

    Raises:
        MissingFileError: no file at ``path`` (nor ``path/last.pt``).
        ConfigError: anything wrong with the file (also a ``ValueError``).
    """
    return StatePriorPolicy.read_checkpoint(path, expected_layout)


def policy_from_checkpoint(
    ckpt: Mapping[str, Any], text_encoder: TextEncoder | None = None, source: str = "checkpoint"
) -> StatePriorPolicy:
    """Rebuild a :class:`StatePriorPolicy` from a dict validated by
    :func:`load_state_checkpoint`."""
    return StatePriorPolicy.from_checkpoint(ckpt, text_encoder, source)


@register_backend("state")
def load_backend(target: str | None = None, **options: Any) -> StatePriorPolicy:
    """``state[:PATH]``: a privileged-state prior checkpoint (default: the shipped one)."""
    path = target if target is not None else DEFAULT_CHECKPOINT  # read at call time
    return StatePriorPolicy.load_target(path, **options)
