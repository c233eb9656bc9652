"""What the in-process flow-matching chunk policies share: the embedded stand-in and the
privileged-state prior (:mod:`assistron.policies.embedded`, :mod:`assistron.policies.state`).

An openpi-like split: a frozen config dataclass (:class:`FlowConfigMixin`: ``to_dict`` /
``from_dict``), the network it creates, a processor that owns the action statistics
(:class:`FlowProcessor`) and the policy (:class:`FlowPolicy`): prompts, velocity field, noise,
unguided sampling, normalization and the checkpoint dict. A subclass names its classes, its
checkpoint format and version, and says how to encode an observation and check the parts of a
checkpoint that are its own. The checks every checkpoint goes through (format, version, keys,
layout, statistics, weights, config value ranges) are the functions here; their errors name
the fix (the subclass's ``train_hint``).
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from torch import Tensor

from assistron.core.flow import sample
from assistron.core.interfaces import ActionLayout
from assistron.errors import ConfigError, DataError, MissingFileError
from assistron.policies.base import FlowChunkPolicy
from assistron.util.files import atomic_write_bytes
from assistron.util.weights import read_torch_file

if TYPE_CHECKING:
    from assistron.policies.embedded.text import TextEncoder

DROID_LAYOUT = ActionLayout()
"""The layout Assistron executes: H=15 at 15 Hz, 32 model dims, first 8 executed."""


class CondFeatures:
    """Mixin of the encoded observations (a dataclass with a ``cond`` (B, width) tensor):
    ``batch`` and ``expand``; a subclass broadcasts its tensors in :meth:`broadcast`."""

    cond: Tensor

    @property
    def batch(self) -> int:
        """Number of observations encoded."""
        return int(self.cond.shape[0])

    def expand(self, batch: int) -> Any:
        """Broadcast a single observation to ``batch`` chunks (no copy)."""
        if batch == self.batch:
            return self
        if self.batch != 1:
            raise ValueError(
                f"features of {self.batch} observations cannot drive a batch of {batch} chunks; "
                "encode one observation per chunk or one observation for all"
            )
        return self.broadcast(batch)

    def broadcast(self, batch: int) -> Any:
        raise NotImplementedError


class FlowConfigMixin:
    """``to_dict`` / ``from_dict`` of a frozen config dataclass with a ``layout``;
    ``_tuple_fields`` are stored as lists, ``_kind`` names the config in errors."""

    _kind: ClassVar[str] = "policy"
    _tuple_fields: ClassVar[tuple[str, ...]] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain-python form for checkpoints."""
        d = dataclasses.asdict(self)  # type: ignore[call-overload]
        for key in self._tuple_fields:
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Any:
        """Inverse of :meth:`to_dict`; unknown keys raise DataError (a newer checkpoint)."""
        known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = set(d) - known
        if unknown:
            raise DataError(
                f"unknown {cls._kind} config keys {sorted(unknown)}: the checkpoint was written "
                "by a newer assistron; upgrade assistron or re-train the checkpoint"
            )
        d = dict(d)
        if isinstance(d.get("layout"), dict):
            d["layout"] = ActionLayout(**d["layout"])
        for key in cls._tuple_fields:
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


def as_float_tensor(x: Any, name: str) -> Tensor:
    """``x`` as a float32 tensor (a tensor as it is, cast), for the processors' inputs."""
    if isinstance(x, Tensor):
        return x.float()
    try:
        return torch.as_tensor(np.asarray(x)).float()
    except Exception as exc:  # pragma: no cover - defensive
        raise ValueError(f"{name} must be array-like; got {type(x).__name__}") from exc


class FlowProcessor:
    """Quantile normalization of the executed action dims (``action_stats``, a
    :class:`~assistron.policies.embedded.processor.QuantileStats`) and the chunk's padding."""

    def __init__(self, config: Any, action_stats: Any) -> None:
        self.config = config
        self.layout: ActionLayout = config.layout
        self.action_stats = action_stats
        if action_stats.dim != self.layout.executed_dims:
            raise ValueError(
                f"action statistics have {action_stats.dim} dims but the layout executes "
                f"{self.layout.executed_dims}; recompute the statistics on the training data"
            )

    def normalize(self, actions: Tensor | np.ndarray) -> Tensor:
        """Executed actions (..., 8) in robot units -> normalized (..., 8)."""
        a = as_float_tensor(actions, "actions")
        if a.shape[-1] != self.layout.executed_dims:
            raise ValueError(
                f"actions must end in {self.layout.executed_dims} executed dims (7 joint "
                f"velocities + gripper); got shape {tuple(a.shape)}"
            )
        return self.action_stats.normalize(a)

    def unnormalize(self, chunk: Tensor) -> Tensor:
        """Normalized chunk (..., D) -> executed actions (..., 8) in robot units."""
        if chunk.shape[-1] not in (self.layout.action_dim, self.layout.executed_dims):
            raise ValueError(
                f"chunk must end in {self.layout.action_dim} (model) or "
                f"{self.layout.executed_dims} (executed) dims; got {tuple(chunk.shape)}"
            )
        return self.action_stats.unnormalize(chunk[..., : self.layout.executed_dims].float())

    def pad(self, actions_norm: Tensor) -> Tensor:
        """Normalized executed actions (..., 8) -> model target (..., D): zeros in the pad."""
        n_pad = self.layout.action_dim - self.layout.executed_dims
        zeros = actions_norm.new_zeros((*actions_norm.shape[:-1], n_pad))
        return torch.cat([actions_norm, zeros], dim=-1)


class FlowPolicy(FlowChunkPolicy):
    """A flow-matching chunk policy built from a config, a processor, a network and the shared
    instruction encoder (all-MiniLM-L6-v2, loaded on the first prompt); a
    :class:`~assistron.core.interfaces.ChunkPolicy` through
    :class:`~assistron.policies.base.FlowChunkPolicy`, the user's command normalized with the
    processor's action statistics.

    A subclass sets the class attributes below and provides ``encode`` and
    :meth:`check_contents` (the checkpoint's parts of its own).
    """

    config_cls: ClassVar[type]
    processor_cls: ClassVar[type]
    model_cls: ClassVar[type]
    checkpoint_format: ClassVar[str]
    checkpoint_version: ClassVar[int]
    kind: ClassVar[str]
    """How errors name the checkpoint (``embedded-policy``, ``state-prior``)."""
    train_hint: ClassVar[str]
    """How to get a checkpoint, the tail of every loading error."""

    def __init__(
        self,
        config: Any,
        processor: Any = None,
        model: Any = None,
        text_encoder: TextEncoder | None = None,
    ) -> None:
        self.config = config
        self.layout: ActionLayout = config.layout
        self.processor = processor or self.processor_cls(config)
        self.model = model or self.model_cls(config)
        self._text_encoder = text_encoder
        self.metadata: dict[str, Any] = {}

    @property
    def measurement_normalizer(self) -> Any:
        """The action statistics that map the user's command into the chunk space."""
        return self.processor.action_stats

    @property
    def text_encoder(self) -> TextEncoder:
        """The instruction encoder (loaded on first use)."""
        if self._text_encoder is None:
            from assistron.policies.embedded.text import shared_text_encoder

            self._text_encoder = shared_text_encoder()
        return self._text_encoder

    def embed_prompts(self, prompts: list[str]) -> Tensor:
        """Instruction embeddings (B, 384), cached per prompt; empty prompts raise ValueError."""
        return self.text_encoder.encode(prompts)

    def instruction(self, observation: Mapping[str, Any], prompt: Any = None) -> Any:
        """``prompt`` (one string, or one per observation), else ``observation["prompt"]`` /
        ``observation["task"]``; ValueError when there is none."""
        if prompt is None:
            prompt = observation.get("prompt", observation.get("task"))
        if prompt is None:
            raise ValueError(
                "no instruction given: pass prompt='open the drawer' (or put it in "
                "observation['prompt'])"
            )
        return prompt

    def embed_batch(self, prompt: Any, batch: int) -> Tensor:
        """Embeddings (batch, 384) of one prompt for the whole batch or one each."""
        prompts = [prompt] * batch if isinstance(prompt, str) else list(prompt)
        if len(prompts) != batch:
            raise ValueError(f"{len(prompts)} prompts for a batch of {batch} observations")
        return self.embed_prompts(prompts)

    def eval_mode(self) -> Any:
        """Inference set-up: eval mode and frozen weights (so VJP guidance differentiates only
        with respect to ``a_t``)."""
        self.model.eval().requires_grad_(False)
        return self

    def velocity_fn(self, features: Any) -> Callable[[Tensor, float], Tensor]:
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

    def sample_noise(
        self, batch: int | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Standard normal noise of chunk shape (H, D), or (batch, H, D)."""
        shape: tuple[int, ...] = (self.layout.horizon, self.layout.action_dim)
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
        (what :class:`assistron.policies.training.evaluate.PolicyController` calls)."""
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
    def checkpoint_header(self) -> dict[str, Any]:
        """The checkpoint's first keys: its format and version."""
        return {"format": self.checkpoint_format, "version": self.checkpoint_version}

    def layout_record(self) -> dict[str, Any]:
        """The checkpoint's ``action_layout``."""
        return self.layout.to_dict()

    def checkpoint_dict(self, train_state: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Everything a checkpoint holds."""
        from assistron.policies.embedded.text import TEXT_ENCODER_NAME

        return {
            **self.checkpoint_header(),
            "config": self.config.to_dict(),
            "action_layout": self.layout_record(),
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
    def check_contents(cls, ckpt: Mapping[str, Any], source: str) -> Any:
        """Validate every part of a checkpoint dict against its config; return the config."""
        raise NotImplementedError

    @classmethod
    def refuse_format(cls, path: Path, ckpt: Any) -> None:
        """Raise ConfigError for a file that is not of this class's checkpoint format."""
        fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
        shown = repr(fmt)[:60] if isinstance(ckpt, dict) else type(ckpt).__name__
        article = "an" if cls.kind[0] in "aeiou" else "a"
        raise ConfigError(
            f"{path} is not {article} {cls.kind} checkpoint (format {shown}); {cls.train_hint}"
        )

    @classmethod
    def read_checkpoint(
        cls, path: str | Path, expected_layout: ActionLayout | None = DROID_LAYOUT
    ) -> dict[str, Any]:
        """Read and validate a checkpoint of this class (dict); errors name the fix.

        Read with ``torch.load(weights_only=True)`` (tensors and plain containers only, never
        code; zip entries CRC-checked, :func:`assistron.util.weights.read_torch_file`); the format,
        version, config, layout, statistics and weights are checked before the network is
        built. ``expected_layout``: the layout the caller executes (None accepts any).

        Raises:
            MissingFileError: no file at ``path`` (nor ``path/last.pt``).
            ConfigError: anything wrong with the file (also a ``ValueError``).
        """
        path = Path(path)
        if path.is_dir():
            path = path / "last.pt"
        if not path.is_file():
            raise MissingFileError(f"no {cls.kind} checkpoint at {path}: {cls.train_hint}")
        ckpt = read_torch_file(path, f"delete it and {cls.train_hint}")
        fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
        if not isinstance(fmt, str) or fmt != cls.checkpoint_format:
            cls.refuse_format(path, ckpt)
        check_version(ckpt.get("version"), cls.checkpoint_version, path, cls.train_hint)
        for key in ("config", "action_layout", "processor", "model"):
            if key not in ckpt:
                raise ConfigError(f"{path} lacks '{key}' (incomplete checkpoint); {cls.train_hint}")
        config = cls.check_contents(ckpt, str(path))
        if expected_layout is not None:
            check_expected_layout(config.layout, expected_layout, path)
        return ckpt

    @classmethod
    def from_checkpoint(
        cls,
        ckpt: Mapping[str, Any],
        text_encoder: TextEncoder | None = None,
        source: str = "checkpoint",
    ) -> Any:
        """Rebuild a policy from a checkpoint dict validated by :meth:`read_checkpoint`;
        ``source`` (the file) starts the error messages."""
        config = cls.config_cls.from_dict(ckpt["config"])  # type: ignore[attr-defined]
        hint = cls.train_hint
        try:
            processor = cls.processor_cls.from_state_dict(config, ckpt["processor"])  # type: ignore[attr-defined]
        except (TypeError, ValueError, KeyError, RuntimeError) as exc:
            raise ConfigError(
                f"{source}: checkpoint processor does not match its config ({exc}); the file is "
                f"inconsistent: {hint}"
            ) from exc
        model = cls.model_cls(config)
        try:
            model.load_state_dict(ckpt["model"], strict=True)
        except RuntimeError as exc:
            lines = str(exc).splitlines()
            detail = "; ".join(ln.strip() for ln in lines[1:3]) or lines[0]
            raise ConfigError(
                f"{source}: checkpoint weights do not match its config ({detail}); "
                f"the file is inconsistent: {hint}"
            ) from exc
        policy = cls(config, processor, model, text_encoder)
        policy.metadata = dict(ckpt.get("metadata") or {})
        return policy

    @classmethod
    def load_target(cls, path: str | Path, **options: Any) -> Any:
        """A registry backend's loader: the checkpoint at ``path`` (a file, or a run folder
        with ``last.pt``), ready for inference; ``options`` go to ``load``."""
        path = Path(path)
        if not (path.is_file() or (path / "last.pt").is_file()):
            raise MissingFileError(f"no {cls.kind} checkpoint at {path}: {cls.train_hint}")
        return cls.load(path, **options)  # type: ignore[attr-defined]


def save_checkpoint(path: str | Path, ckpt: Mapping[str, Any]) -> Path:
    """``torch.save`` to ``path`` through a temporary file and a rename
    (:func:`assistron.util.files.atomic_write_bytes`), so a crash never leaves half a file."""
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(dict(ckpt), buffer)
    atomic_write_bytes(path, buffer.getvalue())
    return path


# ------------------------------------------------------------------ checkpoint checks
def check_version(version: Any, newest: int, path: Path, hint: str) -> None:
    """A positive int no newer than ``newest``, else ConfigError."""
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ConfigError(f"{path} has an invalid checkpoint version {version!r}; {hint}")
    if version > newest:
        raise ConfigError(
            f"{path} has checkpoint version {version}, this assistron reads up to "
            f"{newest}: upgrade assistron or re-train"
        )


def check_expected_layout(layout: ActionLayout, expected: ActionLayout, path: Path) -> None:
    """The checkpoint's (horizon, dims, executed) must be the caller's, else ConfigError."""
    want = (expected.horizon, expected.action_dim, expected.executed_dims)
    have = (layout.horizon, layout.action_dim, layout.executed_dims)
    if have != want:
        raise ConfigError(
            f"{path} was trained for action layout (horizon, dims, executed) {have} but {want} "
            "is expected (DROID: 15, 32, 8); re-train with the matching layout or pass "
            "expected_layout=ActionLayout(...) / None"
        )


def as_checked_tensor(value: Any, where: str, source: str) -> Tensor:
    """``value`` if it is a dense tensor, finite where floating; else ConfigError."""
    if not isinstance(value, Tensor) or value.layout != torch.strided:
        what = type(value).__name__ if not isinstance(value, Tensor) else str(value.layout)
        raise ConfigError(f"{source}: {where} must be a dense tensor, got {what}")
    if value.is_floating_point() and not bool(torch.isfinite(value).all()):
        raise ConfigError(f"{source}: {where} contains NaN or Inf; the checkpoint is corrupt")
    return value


def check_stats(d: Any, dim: int, where: str, source: str) -> None:
    """A processor's quantile statistics: q01/q99/mean/std float tensors of shape (dim,),
    finite, q99 >= q01."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"{source}: processor {where} must be a dict of q01/q99/mean/std")
    t = {}
    for k in ("q01", "q99", "mean", "std"):
        if k not in d:
            raise ConfigError(f"{source}: processor {where} lacks {k!r}")
        t[k] = as_checked_tensor(d[k], f"processor {where}.{k}", source)
        if not t[k].is_floating_point() or tuple(t[k].shape) != (dim,):
            raise ConfigError(
                f"{source}: processor {where}.{k} must be a float tensor of shape ({dim},); "
                f"got {t[k].dtype} {tuple(t[k].shape)}"
            )
    if bool((t["q99"] < t["q01"]).any()):
        raise ConfigError(f"{source}: processor {where} has q99 < q01; the statistics are corrupt")


def check_layout_record(
    ckpt: Mapping[str, Any], layout: ActionLayout, source: str, hint: str
) -> None:
    """The checkpoint's ``action_layout`` dict must repeat its config's layout."""
    got = ckpt["action_layout"]
    if not isinstance(got, Mapping):
        raise ConfigError(f"{source}: 'action_layout' must be a dict; {hint}")
    have = {k: got.get(k) for k in ("horizon", "action_dim", "executed_dims", "fps")}
    plain = all(type(v) in (int, float) for v in have.values())  # no tensors compared to ints
    if not plain or have != layout.to_dict():
        raise ConfigError(
            f"{source}: action_layout {have} differs from the config's layout "
            f"{layout.to_dict()}; the file is inconsistent: {hint}"
        )


def check_records(ckpt: Mapping[str, Any], source: str, hint: str) -> Mapping[str, Any]:
    """``metadata`` and ``train_state`` dicts or None; returns the ``processor`` dict."""
    for key in ("metadata", "train_state"):
        if ckpt.get(key) is not None and not isinstance(ckpt[key], Mapping):
            raise ConfigError(f"{source}: '{key}' must be a dict or None")
    proc = ckpt["processor"]
    if not isinstance(proc, Mapping):
        raise ConfigError(f"{source}: 'processor' must be a dict; {hint}")
    return proc


def check_weights(weights: Any, needed: int, source: str, hint: str, exact: bool) -> None:
    """A state_dict of finite float tensors holding ``needed`` values (``exact``) or not far
    fewer (the network is built before its weights load: a config far larger than its weights
    is refused here; ``load_state_dict`` checks the exact shapes)."""
    if not isinstance(weights, Mapping):
        raise ConfigError(f"{source}: 'model' must be a state_dict; {hint}")
    stored = 0
    for k, v in weights.items():
        t = as_checked_tensor(v, f"weight {k!r}", source)
        if not t.is_floating_point():
            raise ConfigError(f"{source}: weight {k!r} is {t.dtype}, not a float tensor")
        stored += t.numel()
    if (needed != stored) if exact else (needed > 2 * stored + 1_000_000):
        raise ConfigError(
            f"{source}: the config describes a network of {needed:,} parameters but the file "
            f"holds {stored:,} weights; the file is inconsistent: {hint}"
        )


def config_values(raw: Any, source: str, hint: str) -> dict[str, Any]:
    """A checkpoint's config as one flat dict of its values (layout sizes included)."""
    if not isinstance(raw, Mapping) or not all(isinstance(k, str) for k in raw):
        raise ConfigError(f"{source}: 'config' must be a dict of named values; {hint}")
    layout = raw.get("layout", {})
    if not isinstance(layout, Mapping):
        raise ConfigError(f"{source}: config.layout must be a dict; {hint}")
    values = {k: v for k, v in raw.items() if k != "layout"}
    values.update({k: layout[k] for k in ("horizon", "action_dim", "executed_dims") if k in layout})
    return values


def value_problem(
    key: str, v: Any, limits: Mapping[str, int], default: Any, low: int = 1
) -> str | None:
    """What a config value must be, when it is not: an int in ``low..limits[key]`` for a
    sized key, a positive finite number (at most 1e6) where the default is a float."""
    if key in limits:
        ok = isinstance(v, int) and not isinstance(v, bool) and low <= v <= limits[key]
        return None if ok else f"an integer in {low}..{limits[key]}"
    if isinstance(default, float):
        ok = isinstance(v, int | float) and not isinstance(v, bool)
        ok = ok and math.isfinite(v) and 0.0 < v <= 1e6
        return None if ok else "a positive finite number"
    return None


def check_config_values(
    items: Iterable[tuple[str, Any]],
    config_cls: type,
    limits: Mapping[str, int],
    source: str,
    hint: str,
    lows: Mapping[str, int] | None = None,
) -> None:
    """Every ``(key, value)`` within :func:`value_problem`'s bounds, else ConfigError."""
    defaults = {f.name: f.default for f in dataclasses.fields(config_cls)}
    for key, v in items:
        low = (lows or {}).get(key, 1)
        bad = value_problem(key, v, limits, defaults.get(key, dataclasses.MISSING), low)
        if bad is not None:
            raise ConfigError(f"{source}: config.{key} = {v!r} must be {bad}; {hint}")


def build_config(config_cls: Any, raw: Mapping[str, Any], source: str, hint: str) -> Any:
    """``config_cls.from_dict(raw)``, its errors as ConfigError."""
    try:
        return config_cls.from_dict(dict(raw))
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise ConfigError(f"{source}: invalid {config_cls._kind} config ({exc}); {hint}") from exc
