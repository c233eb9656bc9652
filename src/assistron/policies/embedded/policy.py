"""The embedded policy: processor + model + instruction encoder, and its checkpoints.

This is the object the rest of Assistron talks to (paper Sec. 4: the VLA prior
``pi(a | s)`` whose velocity field is guided by the user's command)::

    policy = EmbeddedPolicy.load(path)
    feats = policy.encode(obs, prompt="open the drawer")       # once per chunk
    chunk = guided_sample(policy.velocity_fn(feats), noise, u_n, sigma_n)   # (H, 32) normalized
    actions = policy.unnormalize(chunk)                          # (H, 8) rad/s + gripper
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.errors import ConfigError, MissingFileError
from assistron.files import atomic_write_bytes
from assistron.flow import sample
from assistron.policies.base import FlowChunkPolicy
from assistron.policies.embedded.config import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    ActionLayout,
    EmbeddedPolicyConfig,
)
from assistron.policies.embedded.model import EmbeddedFlowModel, ObsFeatures
from assistron.policies.embedded.processor import EmbeddedProcessor, QuantileStats
from assistron.policies.embedded.text import (
    TEXT_EMBED_DIM,
    TEXT_ENCODER_NAME,
    TextEncoder,
    shared_text_encoder,
)
from assistron.policies.registry import register_backend
from assistron.weights import read_torch_file

DROID_LAYOUT = ActionLayout()
"""The layout Assistron executes: H=15 at 15 Hz, 32 model dims, first 8 executed."""

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "embedded.pt"
"""Where the shipped checkpoint lives (if one was trained and shipped)."""

_TRAIN_HINT = (
    "train one with `assistron policy train --data <recordings> --out <dir>` "
    "or pass the path of an existing embedded-policy checkpoint (.pt)"
)


class EmbeddedPolicy(FlowChunkPolicy):
    """Small language+vision flow-matching action-chunk policy, the default stand-in for pi0.5.

    A :class:`~assistron.interfaces.ChunkPolicy` (``plan``, ``layout``) through
    :class:`~assistron.policies.base.FlowChunkPolicy`; the user's command is normalized with the
    checkpoint's own action statistics.

    Args:
        config: network/layout configuration.
        processor: normalization statistics and preprocessing (identity stats if omitted).
        model: the network (freshly initialised if omitted).
        text_encoder: an instruction encoder; default the shared all-MiniLM-L6-v2 encoder,
            loaded lazily on the first prompt.
    """

    def __init__(
        self,
        config: EmbeddedPolicyConfig,
        processor: EmbeddedProcessor | None = None,
        model: EmbeddedFlowModel | None = None,
        text_encoder: TextEncoder | None = None,
    ) -> None:
        self.config = config
        self.layout: ActionLayout = config.layout
        self.processor = processor or EmbeddedProcessor(config)
        self.model = model or EmbeddedFlowModel(config)
        self._text_encoder = text_encoder
        self.metadata: dict[str, Any] = {}

    @property
    def measurement_normalizer(self) -> QuantileStats:
        """The action statistics that map the user's command into the chunk space."""
        return self.processor.action_stats

    # ------------------------------------------------------------------ text
    @property
    def text_encoder(self) -> TextEncoder:
        """The instruction encoder (loaded on first use)."""
        if self._text_encoder is None:
            self._text_encoder = shared_text_encoder()
        return self._text_encoder

    def embed_prompts(self, prompts: list[str]) -> Tensor:
        """Instruction embeddings (B, 384), cached per prompt; empty prompts raise ValueError."""
        return self.text_encoder.encode(prompts)

    # ------------------------------------------------------------- inference
    def eval_mode(self) -> EmbeddedPolicy:
        """Inference set-up: eval mode and frozen weights (so VJP guidance differentiates only
        with respect to ``a_t``)."""
        self.model.eval().requires_grad_(False)
        return self

    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> ObsFeatures:
        """Cached prefix features of one observation (or a batch of them).

        ``observation``: env keys ``exterior_image``, ``wrist_image`` ((H, W, 3) uint8),
        ``joint_position`` (7,), ``gripper_position`` (1,) -- or a dataset frame with
        ``observation.images.<camera>`` and ``observation.state`` (8,). The instruction comes
        from ``prompt`` or ``observation["prompt"]`` / ``observation["task"]``.
        """
        if prompt is None:
            prompt = observation.get("prompt", observation.get("task"))
        if prompt is None:
            raise ValueError(
                "no instruction given: pass prompt='open the drawer' (or put it in "
                "observation['prompt'])"
            )
        proc = self.processor
        images = {
            c: proc.preprocess_images(proc.image_from_observation(observation, c), f"{c} image")
            for c in self.config.cameras
        }
        state = proc.state_from_observation(observation)
        batch = state.shape[0]
        prompts = [prompt] * batch if isinstance(prompt, str) else list(prompt)
        for c, img in images.items():
            if img.shape[0] != batch:
                raise ValueError(
                    f"{c} image batch {img.shape[0]} does not match the state batch {batch}"
                )
        if len(prompts) != batch:
            raise ValueError(f"{len(prompts)} prompts for a batch of {batch} observations")
        text = self.embed_prompts(prompts)
        with torch.no_grad():
            return self.model.encode(images, proc.state_stats.normalize(state), text)

    def velocity_fn(self, features: ObsFeatures) -> Callable[[Tensor, float], Tensor]:
        """Velocity over the whole chunk given cached features, paper convention.

        The returned ``velocity(a_t, t)`` takes ``a_t`` of shape (H, D) or (B, H, D) (normalized
        actions) and a float ``t`` in [0, 1]; it is differentiable in ``a_t``.
        """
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

    def sample_actions(
        self,
        observation: Mapping[str, Any],
        noise: Tensor | None = None,
        num_steps: int = 10,
        prompt: str | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Unguided chunk (H, D) in normalized space: Euler from ``noise`` (t=0) to t=1."""
        features = self.encode(observation, prompt)
        if noise is None:
            noise = self.sample_noise(features.batch if features.batch > 1 else None, generator)
        with torch.no_grad():
            return sample(self.velocity_fn(features), noise, num_steps=num_steps)

    def sample_noise(
        self, batch: int | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Standard normal noise of chunk shape (H, D), or (batch, H, D)."""
        shape = (self.layout.horizon, self.layout.action_dim)
        if batch is not None:
            shape = (batch, *shape)
        return torch.randn(shape, generator=generator)

    # --------------------------------------------------------- normalization
    def normalize(self, actions: Tensor | np.ndarray) -> Tensor:
        """Executed actions (..., 8) in robot units -> normalized (..., 8)."""
        return self.processor.normalize(actions)

    def unnormalize(self, chunk: Tensor) -> Tensor:
        """Normalized chunk (..., 32) -> executed actions (..., 8): rad/s and gripper 0..1."""
        return self.processor.unnormalize(chunk)

    def normalize_measurement(
        self, u: Tensor | np.ndarray, sigma_u: float | Tensor | np.ndarray
    ) -> tuple[Tensor, Tensor]:
        """User command and variance (robot units) -> (H, 32) ``u_n``, ``sigma_n`` for guidance."""
        return self.processor.normalize_measurement(u, sigma_u)

    # ----------------------------------------------------------- checkpoints
    def checkpoint_dict(self, train_state: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Everything a checkpoint holds."""
        lay = self.layout
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_dict(),
            "action_layout": {
                "horizon": lay.horizon,
                "action_dim": lay.action_dim,
                "executed_dims": lay.executed_dims,
                "fps": lay.fps,
            },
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
        policy = policy_from_checkpoint(ckpt, text_encoder, source=str(path))
        return policy.eval_mode()


def save_checkpoint(path: str | Path, ckpt: Mapping[str, Any]) -> Path:
    """``torch.save`` to ``path`` through a temporary file and a rename
    (:func:`assistron.files.atomic_write_bytes`), so a crash never leaves half a file."""
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(dict(ckpt), buffer)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_checkpoint(
    path: str | Path, expected_layout: ActionLayout | None = DROID_LAYOUT
) -> dict[str, Any]:
    """Read and validate an embedded-policy checkpoint (dict); errors name the fix.

    The file is read with ``torch.load(weights_only=True)``: only tensors and plain containers
    are unpickled, never code (a file holding other Python objects is refused). A zip-format file
    (what ``torch.save`` writes) must pass its CRC32 checks, so a flipped bit is an error rather
    than a silently different weight. Every part of the dict is checked (types, shapes against
    the config, finiteness of weights and statistics, sizes within :data:`_CONFIG_LIMITS`)
    before anything of the config's size is allocated.

    Raises:
        MissingFileError: no file at ``path`` (nor ``path/last.pt``).
        ConfigError: anything wrong with the file's bytes or contents (also a ``ValueError``).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "last.pt"
    if not path.is_file():
        raise MissingFileError(f"no embedded-policy checkpoint at {path}: {_TRAIN_HINT}")
    ckpt = read_torch_file(path, f"delete it and {_TRAIN_HINT}")
    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if not isinstance(fmt, str) or fmt != CHECKPOINT_FORMAT:
        shown = repr(fmt)[:60] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ConfigError(
            f"{path} is not an embedded-policy checkpoint (format {shown}); {_TRAIN_HINT}"
        )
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
        want = {
            "horizon": expected_layout.horizon,
            "action_dim": expected_layout.action_dim,
            "executed_dims": expected_layout.executed_dims,
        }
        have = {"horizon": lay.horizon, "action_dim": lay.action_dim,
                "executed_dims": lay.executed_dims}  # fmt: skip
        if have != want:
            raise ConfigError(
                f"{path} was trained for action layout {have} but {want} is expected "
                "(DROID: horizon 15, 32 dims, 8 executed); re-train with the matching layout "
                "or pass expected_layout=ActionLayout(...) / None"
            )
    return ckpt


_CONFIG_LIMITS: dict[str, int] = {
    "state_dim": 1024, "image_size": 1024, "text_dim": 4096, "width": 8192, "depth": 64,
    "heads": 256, "time_embed_dim": 8192, "vision_channels": 4096, "cameras": 16,
    "horizon": 1024, "action_dim": 1024,
}  # fmt: skip
"""Largest sizes a checkpoint's config may declare (far above anything trained here): larger
ones are refused before a network of that size is built (a crafted file must not exhaust
memory or time)."""


def _as_tensor(value: Any, where: str, source: str) -> Tensor:
    if not isinstance(value, Tensor) or value.layout != torch.strided:
        what = type(value).__name__ if not isinstance(value, Tensor) else str(value.layout)
        raise ConfigError(f"{source}: {where} must be a dense tensor, got {what}")
    if value.is_floating_point() and not bool(torch.isfinite(value).all()):
        raise ConfigError(f"{source}: {where} contains NaN or Inf; the checkpoint is corrupt")
    return value


def _check_stats(d: Any, dim: int, where: str, source: str) -> None:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{source}: processor {where} must be a dict of q01/q99/mean/std")
    t = {}
    for k in ("q01", "q99", "mean", "std"):
        if k not in d:
            raise ConfigError(f"{source}: processor {where} lacks {k!r}")
        t[k] = _as_tensor(d[k], f"processor {where}.{k}", source)
        if not t[k].is_floating_point() or tuple(t[k].shape) != (dim,):
            raise ConfigError(
                f"{source}: processor {where}.{k} must be a float tensor of shape ({dim},); "
                f"got {t[k].dtype} {tuple(t[k].shape)}"
            )
    if bool((t["q99"] < t["q01"]).any()):
        raise ConfigError(f"{source}: processor {where} has q99 < q01; the statistics are corrupt")


def _check_config(raw: Any, source: str) -> EmbeddedPolicyConfig:
    if not isinstance(raw, Mapping) or not all(isinstance(k, str) for k in raw):
        raise ConfigError(f"{source}: 'config' must be a dict of named values; {_TRAIN_HINT}")
    raw = dict(raw)
    layout = raw.get("layout", {})
    if not isinstance(layout, Mapping):
        raise ConfigError(f"{source}: config.layout must be a dict; {_TRAIN_HINT}")
    defaults = {f.name: f.default for f in dataclasses.fields(EmbeddedPolicyConfig)}
    values = {k: v for k, v in raw.items() if k != "layout"}
    values.update({k: layout[k] for k in ("horizon", "action_dim", "executed_dims") if k in layout})
    for key, value in values.items():
        want = defaults.get(key, dataclasses.MISSING)
        items = value if key in ("cameras", "vision_channels") else [value]
        if key in ("cameras", "vision_channels") and not isinstance(value, list | tuple):
            raise ConfigError(f"{source}: config.{key} must be a list, got {value!r}")
        for v in items:
            bad = None
            if key == "cameras" or key == "pad_mode":
                bad = None if isinstance(v, str) else "a string"
            elif key in _CONFIG_LIMITS or key == "latent_seed":
                top = _CONFIG_LIMITS.get(key, 2**63 - 1)
                low = 0 if key == "latent_seed" else 1
                ok = isinstance(v, int) and not isinstance(v, bool) and low <= v <= top
                bad = None if ok else f"an integer in {low}..{top}"
            elif isinstance(want, float):
                ok = isinstance(v, int | float) and not isinstance(v, bool)
                ok = ok and math.isfinite(v) and 0.0 < v <= 1e6
                bad = None if ok else "a positive finite number"
            if bad is not None:
                raise ConfigError(f"{source}: config.{key} = {v!r} must be {bad}; {_TRAIN_HINT}")
    cams = list(values.get("cameras", ()))
    if len(cams) > _CONFIG_LIMITS["cameras"] or len(set(cams)) != len(cams) or "" in cams:
        raise ConfigError(f"{source}: config.cameras must be up to 16 distinct names, got {cams}")
    try:
        return EmbeddedPolicyConfig.from_dict(raw)
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise ConfigError(f"{source}: invalid policy config ({exc}); {_TRAIN_HINT}") from exc


def _check_contents(ckpt: Mapping[str, Any], source: str) -> EmbeddedPolicyConfig:
    """Validate every part of a checkpoint dict against its config; return the config."""
    config = _check_config(ckpt["config"], source)
    got = ckpt["action_layout"]
    if not isinstance(got, Mapping):
        raise ConfigError(f"{source}: 'action_layout' must be a dict; {_TRAIN_HINT}")
    have = {k: got.get(k) for k in ("horizon", "action_dim", "executed_dims", "fps")}
    want = config.layout.to_dict()
    plain = all(type(v) in (int, float) for v in have.values())  # no tensors compared to ints
    if not plain or have != want:
        raise ConfigError(
            f"{source}: action_layout {have} differs from the config's layout "
            f"{config.layout.to_dict()}; the file is inconsistent: {_TRAIN_HINT}"
        )
    name = ckpt.get("text_encoder")
    if name is not None and not isinstance(name, str):
        raise ConfigError(f"{source}: 'text_encoder' must be a model name (a string)")
    if (name or TEXT_ENCODER_NAME) == TEXT_ENCODER_NAME and config.text_dim != TEXT_EMBED_DIM:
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
    _check_stats(proc.get("state_stats"), config.state_dim, "state_stats", source)
    hw = proc.get("image_hw")
    if hw is not None and not (
        isinstance(hw, list | tuple)
        and len(hw) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 16384 for v in hw)
    ):
        raise ConfigError(f"{source}: processor image_hw must be [height, width], got {hw!r}")
    if proc.get("latent") is not None:
        lay = config.layout
        lat = _as_tensor(proc["latent"], "processor latent", source)
        shape = (lay.executed_dims, lay.action_dim - lay.executed_dims)
        if tuple(lat.shape) != shape or not lat.is_floating_point():
            raise ConfigError(
                f"{source}: processor latent must be a float tensor of shape {shape}; got "
                f"{tuple(lat.shape)}"
            )
    weights = ckpt["model"]
    if not isinstance(weights, Mapping):
        raise ConfigError(f"{source}: 'model' must be a state_dict; {_TRAIN_HINT}")
    stored = 0
    for k, v in weights.items():
        t = _as_tensor(v, f"weight {k!r}", source)
        if not t.is_floating_point():
            raise ConfigError(f"{source}: weight {k!r} is {t.dtype}, not a float tensor")
        stored += t.numel()
    # The network is built before its weights are loaded, so a config far larger than the
    # weights it comes with is refused here (the exact shapes are checked by load_state_dict).
    needed = model_parameter_count(config)
    if needed > 2 * stored + 1_000_000:
        raise ConfigError(
            f"{source}: the config describes a network of {needed:,} parameters but the file "
            f"holds {stored:,} weights; the file is inconsistent: {_TRAIN_HINT}"
        )
    return config


def model_parameter_count(cfg: EmbeddedPolicyConfig) -> int:
    """Parameters (and persistent buffers) of ``EmbeddedFlowModel(cfg)``, from the config alone.

    Lets a loader refuse a config whose network would not fit in memory before building it
    (``torch.device("meta")`` would avoid the allocation too, but its first use imports
    ``torch._dynamo`` and triton: 1.4 s, 150 MB, and the EGL ordering hazard of
    :mod:`assistron.gl`). ``tests/policies/test_policy_checkpoint.py`` checks it against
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
        + cfg.state_dim * w + w + w * w + w  # state_proj
        + t * w + w  # text_proj
        + prefix
        + t * w + w + cfg.state_dim * w + w  # cond_text, cond_state
        + cfg.time_embed_dim * w + w + w * w + w  # time_mlp
        + lay.action_dim * w + w + lay.horizon * w  # action_in, action_pos
        + cfg.depth * expert
        + w * (6 * cfg.depth + 2) * w + (6 * cfg.depth + 2) * w  # modulation
        + w * lay.action_dim + lay.action_dim  # action_out
    )  # fmt: skip


def policy_from_checkpoint(
    ckpt: Mapping[str, Any], text_encoder: TextEncoder | None = None, source: str = "checkpoint"
) -> EmbeddedPolicy:
    """Rebuild an :class:`EmbeddedPolicy` from a checkpoint dict validated by
    :func:`load_checkpoint`; ``source`` (the file) starts the error messages."""
    config = EmbeddedPolicyConfig.from_dict(ckpt["config"])
    try:
        processor = EmbeddedProcessor.from_state_dict(config, ckpt["processor"])
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        raise ConfigError(
            f"{source}: checkpoint processor does not match its config ({exc}); the file is "
            f"inconsistent: {_TRAIN_HINT}"
        ) from exc
    model = EmbeddedFlowModel(config)
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as exc:
        lines = str(exc).splitlines()
        detail = "; ".join(ln.strip() for ln in lines[1:3]) or lines[0]
        raise ConfigError(
            f"{source}: checkpoint weights do not match its config ({detail}); "
            f"the file is inconsistent: {_TRAIN_HINT}"
        ) from exc
    policy = EmbeddedPolicy(config, processor, model, text_encoder)
    policy.metadata = dict(ckpt.get("metadata") or {})
    return policy


@register_backend("embedded")
def load_backend(target: str | None = None, **options: Any) -> EmbeddedPolicy:
    """``embedded[:PATH]``: a checkpoint (default: the shipped one), ready for inference."""
    path = Path(target) if target is not None else DEFAULT_CHECKPOINT
    if not (path.is_file() or (path / "last.pt").is_file()):
        raise MissingFileError(f"no embedded-policy checkpoint at {path}: {_TRAIN_HINT}")
    return EmbeddedPolicy.load(path, **options)
