"""The privileged-state prior: processor + model + instruction encoder, and its checkpoints.

PRIVILEGED (rung (c) of the prior-quality ladder): conditioned on the simulator's object poses
and the robot's proprioception, with the sub-task given as language. It is an upper bound on
what a prior can know about the scene, not a vision-language-action model, and it runs only
where ``object_poses`` is in the observation (the simulated cell)::

    policy = StatePriorPolicy.load()                 # the shipped checkpoint
    chunk = policy.plan(ChunkRequest(obs, "open the drawer"))   # (15, 8) rad/s + gripper

It is a :class:`~assistron.interfaces.ChunkPolicy` through
:class:`~assistron.policies.base.FlowChunkPolicy`, with the embedded policy's action layout
(15 x 32, 8 executed, zeros in the padded dims), so the loop, every blender and the
experiments use it unchanged (``--policy state`` or ``state:PATH``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.errors import ConfigError, MissingFileError
from assistron.flow import sample
from assistron.interfaces import ActionLayout
from assistron.policies.base import FlowChunkPolicy
from assistron.policies.embedded.policy import save_checkpoint
from assistron.policies.embedded.processor import QuantileStats
from assistron.policies.embedded.text import (
    TEXT_EMBED_DIM,
    TEXT_ENCODER_NAME,
    TextEncoder,
    shared_text_encoder,
)
from assistron.policies.registry import register_backend
from assistron.policies.state.config import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    StatePriorConfig,
)
from assistron.policies.state.features import object_slice, present_columns, raw_features
from assistron.policies.state.model import StateFeatures, StateFlowModel, model_parameter_count
from assistron.weights import read_torch_file

DROID_LAYOUT = ActionLayout()
"""The layout Assistron executes: H=15 at 15 Hz, 32 model dims, first 8 executed."""

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "state_prior.pt"
"""The shipped privileged-state prior."""

_TRAIN_HINT = (
    "train one with `python benchmarks/state_prior.py` (or assistron.policies.state."
    "train_state_prior) or pass the path of an existing state-prior checkpoint (state:PATH)"
)


class StatePriorProcessor:
    """Quantile normalization of actions (executed dims) and of the observation features.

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
        self.config = config
        self.layout = config.layout
        self.action_stats = action_stats or QuantileStats.identity(self.layout.executed_dims)
        self.feature_stats = feature_stats or QuantileStats.identity(config.feature_dim)
        if self.action_stats.dim != self.layout.executed_dims:
            raise ValueError(
                f"action statistics have {self.action_stats.dim} dims but the layout executes "
                f"{self.layout.executed_dims}; recompute the statistics on the training data"
            )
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

    def normalize(self, actions: Tensor | np.ndarray) -> Tensor:
        """Executed actions (..., 8) in robot units -> normalized (..., 8)."""
        a = (
            torch.as_tensor(np.asarray(actions, np.float32))
            if not isinstance(actions, Tensor)
            else actions.float()
        )
        if a.shape[-1] != self.layout.executed_dims:
            raise ValueError(
                f"actions must end in {self.layout.executed_dims} executed dims; got "
                f"{tuple(a.shape)}"
            )
        return self.action_stats.normalize(a)

    def pad(self, actions_norm: Tensor) -> Tensor:
        """Normalized executed actions (..., 8) -> model target (..., D): zeros in the pad."""
        n_pad = self.layout.action_dim - self.layout.executed_dims
        return torch.cat([actions_norm, actions_norm.new_zeros((*actions_norm.shape[:-1], n_pad))],
                         dim=-1)  # fmt: skip

    def unnormalize(self, chunk: Tensor) -> Tensor:
        """Normalized chunk (..., D) -> executed actions (..., 8) in robot units."""
        if chunk.shape[-1] not in (self.layout.action_dim, self.layout.executed_dims):
            raise ValueError(
                f"chunk must end in {self.layout.action_dim} (model) or "
                f"{self.layout.executed_dims} (executed) dims; got {tuple(chunk.shape)}"
            )
        return self.action_stats.unnormalize(chunk[..., : self.layout.executed_dims].float())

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


class StatePriorPolicy(FlowChunkPolicy):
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

    def __init__(
        self,
        config: StatePriorConfig,
        processor: StatePriorProcessor | None = None,
        model: StateFlowModel | None = None,
        text_encoder: TextEncoder | None = None,
    ) -> None:
        self.config = config
        self.layout: ActionLayout = config.layout
        self.processor = processor or StatePriorProcessor(config)
        self.model = model or StateFlowModel(config)
        self._text_encoder = text_encoder
        self.metadata: dict[str, Any] = {}

    @property
    def measurement_normalizer(self) -> QuantileStats:
        """The action statistics that map the user's command into the chunk space."""
        return self.processor.action_stats

    @property
    def text_encoder(self) -> TextEncoder:
        """The instruction encoder (loaded on first use)."""
        if self._text_encoder is None:
            self._text_encoder = shared_text_encoder()
        return self._text_encoder

    def embed_prompts(self, prompts: list[str]) -> Tensor:
        """Instruction embeddings (B, 384), cached per prompt; empty prompts raise ValueError."""
        return self.text_encoder.encode(prompts)

    def eval_mode(self) -> StatePriorPolicy:
        """Eval mode and frozen weights (VJP guidance differentiates only in ``a_t``)."""
        self.model.eval().requires_grad_(False)
        return self

    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> StateFeatures:
        """Encoded observation (or batch): env keys ``joint_position`` (7,), ``gripper_position``
        (1,) and the privileged ``object_poses`` (5, 7); the instruction from ``prompt`` or
        ``observation["prompt"]``."""
        if prompt is None:
            prompt = observation.get("prompt", observation.get("task"))
        if prompt is None:
            raise ValueError(
                "no instruction given: pass prompt='open the drawer' (or put it in "
                "observation['prompt'])"
            )
        feats = self.processor.features_from_observation(observation)
        batch = feats.shape[0]
        prompts = [prompt] * batch if isinstance(prompt, str) else list(prompt)
        if len(prompts) != batch:
            raise ValueError(f"{len(prompts)} prompts for a batch of {batch} observations")
        text = self.embed_prompts(prompts)
        with torch.no_grad():
            return self.model.encode(feats, text)

    def velocity_fn(self, features: StateFeatures) -> Callable[[Tensor, float], Tensor]:
        """``velocity(a_t, t)`` over the whole chunk, (H, D) or (B, H, D), paper convention,
        differentiable in ``a_t``."""
        h, d = self.layout.horizon, self.layout.action_dim
        model = self.model

        def velocity(a_t: Tensor, t: float) -> Tensor:
            single = a_t.ndim == 2
            a = a_t[None] if single else a_t
            if a.ndim != 3 or tuple(a.shape[1:]) != (h, d):
                raise ValueError(
                    f"a_t must have shape ({h}, {d}) or (B, {h}, {d}); got {tuple(a_t.shape)}"
                )
            v = model.velocity(features, a, t)
            return v[0] if single else v

        return velocity

    def sample_noise(
        self, batch: int | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Standard normal noise of chunk shape (H, D), or (batch, H, D)."""
        shape = (self.layout.horizon, self.layout.action_dim)
        if batch is not None:
            shape = (batch, *shape)
        return torch.randn(shape, generator=generator)

    def sample_actions(
        self,
        observation: Mapping[str, Any],
        noise: Tensor | None = None,
        num_steps: int = 10,
        prompt: str | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Unguided chunk (H, D) in normalized space: Euler from ``noise`` (t=0) to t=1
        (what :class:`assistron.policies.evaluate.PolicyController` calls)."""
        features = self.encode(observation, prompt)
        if noise is None:
            noise = self.sample_noise(features.batch if features.batch > 1 else None, generator)
        with torch.no_grad():
            return sample(self.velocity_fn(features), noise, num_steps=num_steps)

    def normalize(self, actions: Tensor | np.ndarray) -> Tensor:
        """Executed actions (..., 8) in robot units -> normalized (..., 8)."""
        return self.processor.normalize(actions)

    def unnormalize(self, chunk: Tensor) -> Tensor:
        """Normalized chunk (..., 32) -> executed actions (..., 8): rad/s and gripper 0..1."""
        return self.processor.unnormalize(chunk)

    # ----------------------------------------------------------- checkpoints
    def checkpoint_dict(self, train_state: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Everything a checkpoint holds."""
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "privileged": True,
            "config": self.config.to_dict(),
            "action_layout": self.layout.to_dict(),
            "text_encoder": TEXT_ENCODER_NAME,
            "processor": self.processor.state_dict(),
            "model": self.model.state_dict(),
            "metadata": dict(self.metadata),
            "train_state": dict(train_state) if train_state is not None else None,
        }

    def save(self, path: str | Path, train_state: Mapping[str, Any] | None = None) -> Path:
        """Write the checkpoint atomically (temp file + rename)."""
        return save_checkpoint(path, self.checkpoint_dict(train_state))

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
        return policy_from_checkpoint(ckpt, text_encoder, str(source)).eval_mode()


_CONFIG_LIMITS: dict[str, int] = {
    "num_objects": 64, "text_dim": 4096, "text_hidden": 4096, "width": 8192, "depth": 64,
    "time_embed_dim": 8192, "horizon": 1024, "action_dim": 1024, "executed_dims": 1024,
}  # fmt: skip
"""Largest sizes a checkpoint's config may declare (refused before a network is built)."""


def load_state_checkpoint(
    path: str | Path, expected_layout: ActionLayout | None = DROID_LAYOUT
) -> dict[str, Any]:
    """Read and validate a state-prior checkpoint (dict); errors name the fix.

    Read with ``torch.load(weights_only=True)`` (tensors and plain containers only, never code;
    zip entries CRC-checked, :func:`assistron.weights.read_torch_file`); the
    format, version, config, layout, statistics and weights are checked before the network is
    built.

    Raises:
        MissingFileError: no file at ``path`` (nor ``path/last.pt``).
        ConfigError: anything wrong with the file (also a ``ValueError``).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "last.pt"
    if not path.is_file():
        raise MissingFileError(f"no state-prior checkpoint at {path}: {_TRAIN_HINT}")
    ckpt = read_torch_file(path, f"delete it and {_TRAIN_HINT}")
    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if fmt != CHECKPOINT_FORMAT:
        if fmt == "assistron.policies.embedded":
            raise ConfigError(
                f"{path} is an embedded (vision) policy checkpoint, not a privileged-state "
                f"prior: load it with --policy embedded:{path}, or {_TRAIN_HINT}"
            )
        shown = repr(fmt)[:60] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ConfigError(f"{path} is not a state-prior checkpoint (format {shown}); {_TRAIN_HINT}")
    version = ckpt.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ConfigError(f"{path} has an invalid checkpoint version {version!r}; {_TRAIN_HINT}")
    if version > CHECKPOINT_VERSION:
        raise ConfigError(
            f"{path} has checkpoint version {version}, this assistron reads up to "
            f"{CHECKPOINT_VERSION}: upgrade assistron or re-train"
        )
    for key in ("config", "action_layout", "processor", "model"):
        if key not in ckpt:
            raise ConfigError(f"{path} lacks '{key}' (incomplete checkpoint); {_TRAIN_HINT}")
    config = _check_contents(ckpt, str(path))
    if expected_layout is not None:
        lay = config.layout
        want = (expected_layout.horizon, expected_layout.action_dim, expected_layout.executed_dims)
        have = (lay.horizon, lay.action_dim, lay.executed_dims)
        if have != want:
            raise ConfigError(
                f"{path} has action layout (horizon, dims, executed) {have} but {want} is "
                "expected (DROID: 15, 32, 8); re-train with the matching layout or pass "
                "expected_layout=None"
            )
    return ckpt


def _check_config(raw: Any, source: str) -> StatePriorConfig:
    if not isinstance(raw, Mapping) or not all(isinstance(k, str) for k in raw):
        raise ConfigError(f"{source}: 'config' must be a dict of named values; {_TRAIN_HINT}")
    layout = raw.get("layout", {})
    if not isinstance(layout, Mapping):
        raise ConfigError(f"{source}: config.layout must be a dict; {_TRAIN_HINT}")
    values = {k: v for k, v in raw.items() if k != "layout"}
    values.update({k: layout[k] for k in ("horizon", "action_dim", "executed_dims") if k in layout})
    defaults = {f.name: f.default for f in dataclasses.fields(StatePriorConfig)}
    for key, v in values.items():
        if key in _CONFIG_LIMITS:
            ok = isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= _CONFIG_LIMITS[key]
            bad = None if ok else f"an integer in 1..{_CONFIG_LIMITS[key]}"
        elif isinstance(defaults.get(key), float):
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            bad = None if ok and math.isfinite(v) and 0.0 < v <= 1e6 else "a positive number"
        else:
            bad = None
        if bad is not None:
            raise ConfigError(f"{source}: config.{key} = {v!r} must be {bad}; {_TRAIN_HINT}")
    try:
        return StatePriorConfig.from_dict(dict(raw))
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise ConfigError(f"{source}: invalid state-prior config ({exc}); {_TRAIN_HINT}") from exc


def _check_stats(d: Any, dim: int, where: str, source: str) -> None:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{source}: processor {where} must be a dict of q01/q99/mean/std")
    for k in ("q01", "q99", "mean", "std"):
        t = d.get(k)
        if not isinstance(t, Tensor) or not t.is_floating_point() or tuple(t.shape) != (dim,):
            raise ConfigError(
                f"{source}: processor {where}.{k} must be a float tensor of shape ({dim},); the "
                f"checkpoint is corrupt: {_TRAIN_HINT}"
            )
        if not bool(torch.isfinite(t).all()):
            raise ConfigError(f"{source}: processor {where}.{k} contains NaN or Inf")
    if bool((d["q99"] < d["q01"]).any()):
        raise ConfigError(f"{source}: processor {where} has q99 < q01; the statistics are corrupt")


def _check_contents(ckpt: Mapping[str, Any], source: str) -> StatePriorConfig:
    """Validate every part of a checkpoint dict against its config; return the config."""
    config = _check_config(ckpt["config"], source)
    got = ckpt["action_layout"]
    have = (
        {k: got.get(k) for k in ("horizon", "action_dim", "executed_dims", "fps")}
        if (isinstance(got, Mapping))
        else None
    )
    if (
        have is None
        or not all(type(v) in (int, float) for v in have.values())
        or (have != config.layout.to_dict())
    ):
        raise ConfigError(
            f"{source}: action_layout {have} differs from the config's layout "
            f"{config.layout.to_dict()}; the file is inconsistent: {_TRAIN_HINT}"
        )
    name = ckpt.get("text_encoder")
    if name is not None and name != TEXT_ENCODER_NAME:
        raise ConfigError(
            f"{source} was trained with the instruction encoder {name!r}; this assistron has "
            f"{TEXT_ENCODER_NAME!r}: re-train"
        )
    if config.text_dim != TEXT_EMBED_DIM:
        raise ConfigError(
            f"{source}: config.text_dim is {config.text_dim} but {TEXT_ENCODER_NAME} embeds in "
            f"{TEXT_EMBED_DIM} dims; the file is inconsistent: {_TRAIN_HINT}"
        )
    for key in ("metadata", "train_state"):
        if ckpt.get(key) is not None and not isinstance(ckpt[key], Mapping):
            raise ConfigError(f"{source}: '{key}' must be a dict or None")
    proc = ckpt["processor"]
    if not isinstance(proc, Mapping):
        raise ConfigError(f"{source}: 'processor' must be a dict; {_TRAIN_HINT}")
    _check_stats(proc.get("action_stats"), config.layout.executed_dims, "action_stats", source)
    _check_stats(proc.get("feature_stats"), config.feature_dim, "feature_stats", source)
    weights = ckpt["model"]
    if not isinstance(weights, Mapping):
        raise ConfigError(f"{source}: 'model' must be a state_dict; {_TRAIN_HINT}")
    stored = 0
    for k, v in weights.items():
        if not isinstance(v, Tensor) or v.layout != torch.strided or not v.is_floating_point():
            raise ConfigError(f"{source}: weight {k!r} must be a dense float tensor")
        if not bool(torch.isfinite(v).all()):
            raise ConfigError(f"{source}: weight {k!r} contains NaN or Inf; the file is corrupt")
        stored += v.numel()
    needed = model_parameter_count(config)
    if needed != stored:
        raise ConfigError(
            f"{source}: the config describes a network of {needed:,} parameters but the file "
            f"holds {stored:,} weights; the file is inconsistent: {_TRAIN_HINT}"
        )
    return config


def policy_from_checkpoint(
    ckpt: Mapping[str, Any], text_encoder: TextEncoder | None = None, source: str = "checkpoint"
) -> StatePriorPolicy:
    """Rebuild a :class:`StatePriorPolicy` from a dict validated by
    :func:`load_state_checkpoint`."""
    config = StatePriorConfig.from_dict(dict(ckpt["config"]))
    try:
        processor = StatePriorProcessor.from_state_dict(config, ckpt["processor"])
    except (TypeError, ValueError, KeyError) as exc:
        raise ConfigError(f"{source}: processor does not match its config ({exc})") from exc
    model = StateFlowModel(config)
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as exc:
        lines = str(exc).splitlines()
        detail = "; ".join(ln.strip() for ln in lines[1:3]) or lines[0]
        raise ConfigError(
            f"{source}: checkpoint weights do not match its config ({detail}); {_TRAIN_HINT}"
        ) from exc
    policy = StatePriorPolicy(config, processor, model, text_encoder)
    policy.metadata = dict(ckpt.get("metadata") or {})
    return policy


@register_backend("state")
def load_backend(target: str | None = None, **options: Any) -> StatePriorPolicy:
    """``state[:PATH]``: a privileged-state prior checkpoint (default: the shipped one)."""
    path = Path(target) if target is not None else DEFAULT_CHECKPOINT
    if not (path.is_file() or (path / "last.pt").is_file()):
        raise MissingFileError(f"no state-prior checkpoint at {path}: {_TRAIN_HINT}")
    return StatePriorPolicy.load(path, **options)
