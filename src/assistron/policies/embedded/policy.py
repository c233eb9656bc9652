"""The embedded policy: processor + model + instruction encoder, and its checkpoints.

This is the object the rest of Assistron talks to (paper Sec. 4: the VLA prior
``pi(a | s)`` whose velocity field is guided by the user's command)::

    policy = EmbeddedPolicy.load(path)
    feats = policy.encode(obs, prompt="open the drawer")       # once per chunk
    chunk = guided_sample(policy.velocity_fn(feats), noise, u_n, sigma_n)   # (H, 32) normalized
    actions = policy.unnormalize(chunk)                          # (H, 8) rad/s + gripper
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.errors import MissingFileError
from assistron.flow import sample
from assistron.policies.base import FlowChunkPolicy
from assistron.policies.registry import register_backend
from assistron.policies.embedded.config import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    ActionLayout,
    EmbeddedPolicyConfig,
)
from assistron.policies.embedded.model import EmbeddedFlowModel, ObsFeatures
from assistron.policies.embedded.processor import EmbeddedProcessor, QuantileStats
from assistron.policies.embedded.text import TEXT_ENCODER_NAME, TextEncoder, shared_text_encoder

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
        policy = policy_from_checkpoint(ckpt, text_encoder)
        return policy.eval_mode()


def save_checkpoint(path: str | Path, ckpt: Mapping[str, Any]) -> Path:
    """``torch.save`` to ``path`` through a temporary file, so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(dict(ckpt), tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a checkpoint is meant to be shared
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def load_checkpoint(
    path: str | Path, expected_layout: ActionLayout | None = DROID_LAYOUT
) -> dict[str, Any]:
    """Read and validate an embedded-policy checkpoint (dict); errors name the fix."""
    path = Path(path)
    if path.is_dir():
        path = path / "last.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no embedded-policy checkpoint at {path}: {_TRAIN_HINT}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(
            f"{path} is not a readable checkpoint (corrupt or truncated: {type(exc).__name__}); "
            f"delete it and {_TRAIN_HINT}"
        ) from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{path} is not an embedded-policy checkpoint (format "
            f"{ckpt.get('format') if isinstance(ckpt, dict) else type(ckpt).__name__!r}); "
            f"{_TRAIN_HINT}"
        )
    version = ckpt.get("version")
    if not isinstance(version, int) or version > CHECKPOINT_VERSION:
        raise ValueError(
            f"{path} has checkpoint version {version}, this assistron reads up to "
            f"{CHECKPOINT_VERSION}: upgrade assistron or re-train"
        )
    for key in ("config", "action_layout", "processor", "model"):
        if key not in ckpt:
            raise ValueError(f"{path} lacks '{key}' (incomplete checkpoint); {_TRAIN_HINT}")
    if expected_layout is not None:
        got = ckpt["action_layout"]
        want = {
            "horizon": expected_layout.horizon,
            "action_dim": expected_layout.action_dim,
            "executed_dims": expected_layout.executed_dims,
        }
        have = {k: got.get(k) for k in want}
        if have != want:
            raise ValueError(
                f"{path} was trained for action layout {have} but {want} is expected "
                "(DROID: horizon 15, 32 dims, 8 executed); re-train with the matching layout "
                "or pass expected_layout=ActionLayout(...) / None"
            )
    return ckpt


def policy_from_checkpoint(
    ckpt: Mapping[str, Any], text_encoder: TextEncoder | None = None
) -> EmbeddedPolicy:
    """Rebuild an :class:`EmbeddedPolicy` from a validated checkpoint dict."""
    config = EmbeddedPolicyConfig.from_dict(ckpt["config"])
    processor = EmbeddedProcessor.from_state_dict(config, ckpt["processor"])
    model = EmbeddedFlowModel(config)
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as exc:
        raise ValueError(
            f"checkpoint weights do not match its config ({str(exc).splitlines()[0]}); "
            f"the file is inconsistent: {_TRAIN_HINT}"
        ) from exc
    policy = EmbeddedPolicy(config, processor, model, text_encoder)
    policy.metadata = dict(ckpt.get("metadata") or {})
    return policy


@register_backend("embedded")
def load_backend(target: str | None = None, **options: Any) -> EmbeddedPolicy:
    """``embedded[:PATH]``: a checkpoint (default: the shipped one), ready for inference."""
    if target is None and not DEFAULT_CHECKPOINT.is_file():
        raise MissingFileError(f"no embedded-policy checkpoint shipped at {DEFAULT_CHECKPOINT}: "
                               f"{_TRAIN_HINT}")  # fmt: skip
    return EmbeddedPolicy.load(target, **options)
