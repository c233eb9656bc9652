"""The embedded policy: processor + model + instruction encoder, and its checkpoints.

This is the object the rest of Assistron talks to (paper Sec. 4: the VLA prior
``pi(a | s)`` whose velocity field is guided by the user's command)::

    policy = EmbeddedPolicy.load(path)
    feats = policy.encode(obs, prompt="open the drawer")       # once per chunk
    chunk = guided_sample(policy.velocity_fn(feats), noise, u_n, sigma_n)   # (H, 32) normalized
    actions = policy.unnormalize(chunk)                          # (H, 8) rad/s + gripper

What it shares with the privileged-state prior (prompts, velocity field, sampling,
normalization, the checkpoint checks) is :class:`~assistron.policies.flow_base.FlowPolicy`.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.errors import ConfigError
from assistron.policies import flow_base
from assistron.policies.embedded.config import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    ActionLayout,
    EmbeddedPolicyConfig,
)
from assistron.policies.embedded.model import EmbeddedFlowModel, ObsFeatures
from assistron.policies.embedded.processor import EmbeddedProcessor, QuantileStats
from assistron.policies.embedded.text import TEXT_EMBED_DIM, TEXT_ENCODER_NAME, TextEncoder
from assistron.policies.flow_base import DROID_LAYOUT, FlowPolicy, save_checkpoint
from assistron.policies.registry import register_backend

__all__ = [
    "DEFAULT_CHECKPOINT",
    "DROID_LAYOUT",
    "EmbeddedPolicy",
    "load_checkpoint",
    "model_parameter_count",
    "policy_from_checkpoint",
    "save_checkpoint",
]

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "embedded.pt"
"""Where the shipped checkpoint lives (if one was trained and shipped)."""

_TRAIN_HINT = (
    "train one with `assistron policy train --data <recordings> --out <dir>` "
    "or pass the path of an existing embedded-policy checkpoint (.pt)"
)

_CONFIG_LIMITS: dict[str, int] = {
    "state_dim": 1024,
    "image_size": 1024,
    "text_dim": 4096,
    "width": 8192,
    "depth": 64,
    "heads": 256,
    "time_embed_dim": 8192,
    "vision_channels": 4096,
    "cameras": 16,
    "horizon": 1024,
    "action_dim": 1024,
}
"""Largest sizes a checkpoint's config may declare (far above anything trained here): larger
ones are refused before a network of that size is built (a crafted file must not exhaust
memory or time)."""


class EmbeddedPolicy(FlowPolicy):
    """Small language+vision flow-matching action-chunk policy, the default stand-in for pi0.5.

    A :class:`~assistron.core.interfaces.ChunkPolicy` (``plan``, ``layout``) through
    :class:`~assistron.policies.flow_base.FlowPolicy`; the user's command is normalized with the
    checkpoint's own action statistics.

    Args:
        config: network/layout configuration.
        processor: normalization statistics and preprocessing (identity stats if omitted).
        model: the network (freshly initialised if omitted).
        text_encoder: an instruction encoder; default the shared all-MiniLM-L6-v2 encoder,
            loaded lazily on the first prompt.
    """

    config_cls = EmbeddedPolicyConfig
    processor_cls = EmbeddedProcessor
    model_cls = EmbeddedFlowModel
    checkpoint_format = CHECKPOINT_FORMAT
    checkpoint_version = CHECKPOINT_VERSION
    kind = "embedded-policy"
    train_hint = _TRAIN_HINT

    config: EmbeddedPolicyConfig
    processor: EmbeddedProcessor
    model: EmbeddedFlowModel

    @property
    def measurement_normalizer(self) -> QuantileStats:
        """The action statistics that map the user's command into the chunk space."""
        return self.processor.action_stats

    @property
    def observation_keys(self) -> tuple[str, ...]:  # type: ignore[override]
        """What :meth:`encode` reads of an env observation: its cameras and the joints."""
        return (*self.image_inputs, "joint_position", "gripper_position")

    @property
    def image_inputs(self) -> dict[str, int]:
        """The camera images it reads and the size its network takes them at (pixels): a
        simulated camera rendered at that size needs no resize."""
        return {f"{c}_image": self.config.image_size for c in self.config.cameras}

    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> ObsFeatures:
        """Cached prefix features of one observation (or a batch of them).

        ``observation``: env keys ``exterior_image``, ``wrist_image`` ((H, W, 3) uint8),
        ``joint_position`` (7,), ``gripper_position`` (1,) -- or a dataset frame with
        ``observation.images.<camera>`` and ``observation.state`` (8,). The instruction comes
        from ``prompt`` or ``observation["prompt"]`` / ``observation["task"]``.
        """
        prompt = self.instruction(observation, prompt)
        proc = self.processor
        images = {
            c: proc.preprocess_images(proc.image_from_observation(observation, c), f"{c} image")
            for c in self.config.cameras
        }
        state = proc.state_from_observation(observation)
        batch = state.shape[0]
        for c, img in images.items():
            if img.shape[0] != batch:
                raise ValueError(
                    f"{c} image batch {img.shape[0]} does not match the state batch {batch}"
                )
        text = self.embed_batch(prompt, batch)
        with torch.no_grad():
            return self.model.encode(images, proc.state_stats.normalize(state), text)

    def normalize_measurement(
        self, u: Tensor | np.ndarray, sigma_u: float | Tensor | np.ndarray
    ) -> tuple[Tensor, Tensor]:
        """User command and variance (robot units) -> (H, 32) ``u_n``, ``sigma_n`` for guidance."""
        return self.processor.normalize_measurement(u, sigma_u)

    # ----------------------------------------------------------- checkpoints
    def layout_record(self) -> dict[str, Any]:
        """The checkpoint's ``action_layout``: horizon, dims, executed dims and rate."""
        lay = self.layout
        return {
            "horizon": lay.horizon,
            "action_dim": lay.action_dim,
            "executed_dims": lay.executed_dims,
            "fps": lay.fps,
        }

    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        expected_layout: ActionLayout | None = DROID_LAYOUT,
        text_encoder: TextEncoder | None = None,
    ) -> EmbeddedPolicy:
        """Load a checkpoint for inference (eval mode, frozen weights).

        ``expected_layout``: the action layout the caller executes (DROID by default); a
        checkpoint of another layout is refused. ``None`` accepts any layout.
        """
        ckpt = load_checkpoint(path if path is not None else DEFAULT_CHECKPOINT, expected_layout)
        name = ckpt.get("text_encoder") or TEXT_ENCODER_NAME
        if text_encoder is None and name != TEXT_ENCODER_NAME:
            raise ConfigError(
                f"{path} was trained with the instruction encoder {name!r}, but the built-in one "
                f"is {TEXT_ENCODER_NAME!r}: pass text_encoder=<that encoder> or re-train"
            )
        policy = cls.from_checkpoint(ckpt, text_encoder, source=str(path))
        return policy.eval_mode()

    @classmethod
    def check_contents(cls, ckpt: Mapping[str, Any], source: str) -> EmbeddedPolicyConfig:
        """Validate every part of a checkpoint dict against its config; return the config."""
        config = _check_config(ckpt["config"], source)
        flow_base.check_layout_record(ckpt, config.layout, source, _TRAIN_HINT)
        name = ckpt.get("text_encoder")
        if name is not None and not isinstance(name, str):
            raise ConfigError(f"{source}: 'text_encoder' must be a model name (a string)")
        if (name or TEXT_ENCODER_NAME) == TEXT_ENCODER_NAME and config.text_dim != TEXT_EMBED_DIM:
            raise ConfigError(
                f"{source}: config.text_dim is {config.text_dim} but {TEXT_ENCODER_NAME} embeds "
                f"in {TEXT_EMBED_DIM} dims; the file is inconsistent: {_TRAIN_HINT}"
            )
        proc = flow_base.check_records(ckpt, source, _TRAIN_HINT)
        _check_processor(proc, config, source)
        needed = model_parameter_count(config)
        flow_base.check_weights(ckpt["model"], needed, source, _TRAIN_HINT, exact=False)
        return config


def load_checkpoint(
    path: str | Path, expected_layout: ActionLayout | None = DROID_LAYOUT
) -> dict[str, Any]:
    """Read and validate an embedded-policy checkpoint (dict); errors name the fix.

    The file is read with ``torch.load(weights_only=True)``: only tensors and plain containers
    are unpickled, never code (a file holding other Python objects is refused). A zip-format file
    (what ``torch.save`` writes) must pass its CRC32 checks, so a flipped bit is an error rather
    than a silently different weight. Every part of the dict is checked (types, shapes against
    the config, finiteness of weights and statistics, sizes within :data:`_CONFIG_LIMITS`)
    before anything of the config's size is allocated
    (:meth:`~assistron.policies.flow_base.FlowPolicy.read_checkpoint`).

    Raises:
        MissingFileError: no file at ``path`` (nor ``path/last.pt``).
        ConfigError: anything wrong with the file's bytes or contents (also a ``ValueError``).
    """
    return EmbeddedPolicy.read_checkpoint(path, expected_layout)


def _check_config(raw: Any, source: str) -> EmbeddedPolicyConfig:
    values = flow_base.config_values(raw, source, _TRAIN_HINT)
    items = []
    for key, value in values.items():
        listed = key in ("cameras", "vision_channels")
        if listed and not isinstance(value, list | tuple):
            raise ConfigError(f"{source}: config.{key} must be a list, got {value!r}")
        for v in value if listed else [value]:
            if key in ("cameras", "pad_mode") and not isinstance(v, str):
                raise ConfigError(f"{source}: config.{key} = {v!r} must be a string; {_TRAIN_HINT}")
            items.append((key, v))
    limits = {**_CONFIG_LIMITS, "latent_seed": 2**63 - 1}
    limits.pop("cameras")  # camera names are strings; their count is checked below
    flow_base.check_config_values(
        items, EmbeddedPolicyConfig, limits, source, _TRAIN_HINT, lows={"latent_seed": 0}
    )
    cams = list(values.get("cameras", ()))
    if len(cams) > _CONFIG_LIMITS["cameras"] or len(set(cams)) != len(cams) or "" in cams:
        raise ConfigError(f"{source}: config.cameras must be up to 16 distinct names, got {cams}")
    return flow_base.build_config(EmbeddedPolicyConfig, raw, source, _TRAIN_HINT)


def _check_processor(proc: Mapping[str, Any], config: EmbeddedPolicyConfig, source: str) -> None:
    lay = config.layout
    flow_base.check_stats(proc.get("action_stats"), lay.executed_dims, "action_stats", source)
    flow_base.check_stats(proc.get("state_stats"), config.state_dim, "state_stats", source)
    hw = proc.get("image_hw")
    if hw is not None and not (
        isinstance(hw, list | tuple)
        and len(hw) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 16384 for v in hw)
    ):
        raise ConfigError(f"{source}: processor image_hw must be [height, width], got {hw!r}")
    if proc.get("latent") is not None:
        lat = flow_base.as_checked_tensor(proc["latent"], "processor latent", source)
        shape = (lay.executed_dims, lay.action_dim - lay.executed_dims)
        if tuple(lat.shape) != shape or not lat.is_floating_point():
            raise ConfigError(
                f"{source}: processor latent must be a float tensor of shape {shape}; got "
                f"{tuple(lat.shape)}"
            )


def model_parameter_count(cfg: EmbeddedPolicyConfig) -> int:
    """Parameters (and persistent buffers) of ``EmbeddedFlowModel(cfg)``, from the config alone.

    Lets a loader refuse a config whose network would not fit in memory before building it
    (``torch.device("meta")`` would avoid the allocation too, but its first use imports
    ``torch._dynamo`` and triton: 1.4 s, 150 MB, and the EGL ordering hazard of
    :mod:`assistron.util.gl`). ``tests/policies/test_policy_checkpoint.py`` checks it against
    the real model, so a change of the network that is not reflected here fails there.
    """
    w, lay, t = cfg.width, cfg.layout, cfg.text_dim
    hidden = int(w * cfg.mlp_ratio)
    chans = (3, *cfg.vision_channels)
    trunk = sum(
        9 * c_in * c_out + c_out + 9 * c_out * c_out + c_out + 4 * c_out + t * 2 * c_out + 2 * c_out
        for c_in, c_out in itertools.pairwise(chans)
    )
    trunk += chans[-1] * w + w + cfg.tokens_per_camera * w
    prefix = 4 * w * w + 4 * w + 4 * w + w * hidden + hidden + hidden * w + w
    expert = 3 * w * w + 3 * w + 2 * w + 2 * w * w + 2 * w + w * w + w
    expert += w * hidden + hidden + hidden * w + w
    return (
        len(cfg.cameras) * (trunk + w)
        + cfg.state_dim * w
        + w
        + w * w
        + w  # state_proj
        + t * w
        + w  # text_proj
        + prefix
        + t * w
        + w
        + cfg.state_dim * w
        + w  # cond_text, cond_state
        + cfg.time_embed_dim * w
        + w
        + w * w
        + w  # time_mlp
        + lay.action_dim * w
        + w
        + lay.horizon * w  # action_in, action_pos
        + cfg.depth * expert
        + w * (6 * cfg.depth + 2) * w
        + (6 * cfg.depth + 2) * w  # modulation
        + w * lay.action_dim
        + lay.action_dim  # action_out
    )


def policy_from_checkpoint(
    ckpt: Mapping[str, Any], text_encoder: TextEncoder | None = None, source: str = "checkpoint"
) -> EmbeddedPolicy:
    """Rebuild an :class:`EmbeddedPolicy` from a checkpoint dict validated by
    :func:`load_checkpoint`; ``source`` (the file) starts the error messages."""
    return EmbeddedPolicy.from_checkpoint(ckpt, text_encoder, source)


@register_backend("embedded")
def load_backend(target: str | None = None, **options: Any) -> EmbeddedPolicy:
    """``embedded[:PATH]``: a checkpoint (default: the shipped one), ready for inference."""
    path = target if target is not None else DEFAULT_CHECKPOINT  # read at call time
    return EmbeddedPolicy.load_target(path, **options)
