"""The :class:`Blender` protocol and its registry."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Protocol

import torch
from torch import Tensor

from assistron.core.flow import Velocity
from assistron.errors import ConfigError
from assistron.util.registry import Registry

Guide = Callable[[Velocity], Velocity]
"""A velocity field (paper convention) -> the guided velocity field, for any denoising loop."""


class Blender(Protocol):
    """Fuses a normalized user measurement ``u`` (``sigma`` its variance, ``inf`` = unmeasured)
    with the policy's velocity field into one normalized chunk.

    ``uses_policy``: False for a blender that ignores the VLA (Direct): the loop then executes the
    user's command without asking the policy. ``label``: how figures and tables name it;
    ``color``: its colour in the figures.
    Optional, ``denoiser(u, sigma)``: the blender's guidance for a backend that runs its own
    denoising loop (LeRobot's), a map from the policy's velocity field to the guided one
    (:func:`loop_guide`); a blender without it fuses outside the loop, by ``fuse`` on the
    policy's velocity field.
    """

    name: ClassVar[str]
    label: ClassVar[str]
    color: ClassVar[str]
    uses_policy: ClassVar[bool]

    def fuse(
        self, velocity: Velocity, noise: Tensor, u: Tensor, sigma: Tensor, num_steps: int
    ) -> Tensor: ...


BLENDERS: Registry[type] = Registry("blending")
"""name -> Blender class (filled by :func:`register_blender`)."""


def register_blender(cls: type) -> type:
    """Class decorator: make ``cls`` available as ``make_blender(cls.name, ...)``."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__name__} needs a class attribute `name`")
    return BLENDERS.add(name, cls, getattr(cls, "label", None))


def blender_names() -> tuple[str, ...]:
    """Registered blender names, in registration order."""
    return BLENDERS.names()


def get_blender(name: str) -> type:
    """The registered class for ``name``; an unknown name raises ValueError listing the known."""
    key = str(name).strip().lower()
    if key not in BLENDERS:
        raise BLENDERS.unknown(name)
    return BLENDERS.get(key)


def loop_guide(blender: Blender, u: Tensor, sigma: Tensor) -> Guide | None:
    """``blender.denoiser(u, sigma)``, the guidance it puts inside a backend's own denoising
    loop, or None when it has none (it fuses with ``fuse``)."""
    denoiser = getattr(blender, "denoiser", None)
    return None if denoiser is None else denoiser(u, sigma)


def make_blender(name: str, params: Mapping[str, Any] | None = None) -> Blender:
    """An instance of the blender ``name`` with its parameters (unknown ones raise ValueError)."""
    cls: Callable[..., Blender] = get_blender(name)
    try:
        return cls(**dict(params or {}))
    except TypeError as exc:
        raise ConfigError(
            f"bad parameters {dict(params or {})} for blending {name!r}: {exc}"
        ) from exc


def check_command(a: Tensor, u: Tensor, name_a: str) -> Tensor:
    """``u`` as a tensor like ``a`` (one value per chunk element, finite); else ValueError."""
    u = torch.as_tensor(u, dtype=a.dtype, device=a.device)
    if u.shape != a.shape and u.shape != a.shape[1:]:
        raise ValueError(
            f"u has shape {tuple(u.shape)} but {name_a} has shape {tuple(a.shape)}; "
            "pass one value per chunk element"
        )
    if not torch.isfinite(u).all():
        raise ValueError("u contains NaN or Inf; use a mask for elements without a command")
    return u


def check_mask(mask: Tensor | None, ref: Tensor) -> Tensor:
    """``mask`` as a bool tensor of the chunk's shape (None: every element commanded)."""
    if mask is None:
        return torch.ones(ref.shape, dtype=torch.bool, device=ref.device)
    mask = torch.as_tensor(mask, dtype=torch.bool, device=ref.device)
    if mask.shape != ref.shape and mask.shape != ref.shape[1:]:
        raise ValueError(
            f"mask has shape {tuple(mask.shape)} but the chunk has shape {tuple(ref.shape)}"
        )
    return mask
