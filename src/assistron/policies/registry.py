"""Policy backends: one name each, built from a spec string by :func:`make_policy`.

A spec says which backend and what to load::

    embedded                  the shipped embedded stand-in (src/assistron/policies/checkpoints)
    embedded:PATH | PATH.pt   an embedded-policy checkpoint
    lerobot:PATH_OR_HUB_ID    a LeRobot flow-matching policy (pi0.5, pi0, SmolVLA, ...) with
                              posterior guidance inside its denoising loop
    state[:PATH]              the privileged-state flow-matching prior (object poses +
                              proprioception; an upper bound on the prior, not a VLA)
    paper_regime[:K=V,...]    rung (d): the paper's regime as a labelled control (scripted
                              reaching, contact failures, a stated spread; not a VLA)
    ws://HOST:PORT            a remote `assistron serve` (or any openpi-protocol) server

Backends register a loader with :func:`register_backend` (like LeRobot's ``register_subclass``
+ ``make_policy``). The built-in ones are imported only when used, so the embedded default
never pays for importing lerobot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistron.core.interfaces import ChunkPolicy
from assistron.errors import ConfigError
from assistron.util.registry import Registry

Loader = Callable[..., ChunkPolicy]
"""``loader(target, **options) -> ChunkPolicy``; ``target`` is the part after ``backend:``."""

_BACKENDS: Registry[Loader] = Registry(
    "policy backend",
    {
        "embedded": ("assistron.policies.embedded.policy", "embedded[:PATH]: the vision stand-in"),
        "lerobot": ("assistron.policies.lerobot", "lerobot:PATH_OR_ID: pi0.5, pi0, SmolVLA"),
        "state": ("assistron.policies.state", "state[:PATH]: the privileged-state prior"),
        "paper_regime": (
            "assistron.policies.paper_regime",
            "paper_regime[:K=V,...]: rung (d), the paper's regime as a labelled control",
        ),
        "remote": ("assistron.policies.remote.client", "ws://HOST:PORT: an openpi server"),
    },
)


def policy_help(default: str = "the shipped embedded policy") -> str:
    """The ``--policy`` help of every entry point, generated from the registered backends."""
    return f"{_BACKENDS.help_text()} (default: {default})"


def register_backend(name: str) -> Callable[[Loader], Loader]:
    """Decorator: register ``loader`` as backend ``name``."""
    return _BACKENDS.register(name)


def backend_names() -> tuple[str, ...]:
    """Every known backend (registered or built in)."""
    return _BACKENDS.names()


@dataclass(frozen=True)
class PolicySpec:
    """A parsed spec: ``backend`` and ``target`` (a path, hub id or URL; None = default)."""

    backend: str
    target: str | None = None

    def __str__(self) -> str:
        if self.backend == "remote":
            return str(self.target)
        return self.backend if self.target is None else f"{self.backend}:{self.target}"


def parse_policy(spec: str | Path | PolicySpec | None) -> PolicySpec:
    """Parse a spec (see the module docstring); a bare path means an embedded checkpoint."""
    if isinstance(spec, PolicySpec):
        return spec
    if spec is None or str(spec).strip() == "":
        return PolicySpec("embedded")
    text = str(spec).strip()
    if text in backend_names():  # a bare backend name: its default model
        return PolicySpec(text)
    if text.startswith(("ws://", "wss://")):
        return PolicySpec("remote", text)
    head, sep, rest = text.partition(":")
    if sep and head in backend_names():
        return PolicySpec(head, rest or None)
    if sep and len(head) > 1 and not Path(text).exists():
        raise ConfigError(
            f"unknown policy backend {head!r} in {text!r}; use one of "
            f"{', '.join(backend_names())} (e.g. embedded:PATH, lerobot:PATH_OR_ID, ws://HOST:PORT)"
        )
    return PolicySpec("embedded", text)


def make_policy(spec: str | Path | PolicySpec | None = None, **options: Any) -> ChunkPolicy:
    """The policy a spec names, ready for inference (eval mode, frozen weights)."""
    parsed = parse_policy(spec)
    return _BACKENDS.get(parsed.backend)(parsed.target, **options)
