"""One named registry for every pluggable kind of thing whose entries are looked up by a name
from the command line: policy backends (``--policy``), robot backends (``--robot``) and sweep
executors (``--backend``). An entry is registered once (a second, different one under the same
name is refused); a *built-in* entry may instead name the module that registers it, imported on
first use, so that a default never pays for importing what another backend needs (lerobot, Ray).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping

from assistron.errors import ConfigError

__all__ = ["Registry"]


class Registry[T]:
    """``kind``: what the entries are, for messages ("policy backend"); ``modules``: built-in
    names and the module whose import registers each."""

    def __init__(self, kind: str, modules: Mapping[str, str] | None = None) -> None:
        self.kind = kind
        self._entries: dict[str, T] = {}
        self._modules = dict(modules or {})

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator: ``entry`` is the one called ``name``."""

        def deco(entry: T) -> T:
            return self.add(name, entry)

        return deco

    def add(self, name: str, entry: T) -> T:
        if name in self._entries and self._entries[name] is not entry:
            raise ValueError(f"a {self.kind} named {name!r} is already registered")
        self._entries[name] = entry
        return entry

    def remove(self, name: str) -> None:
        """Forget a registered entry (a plugin or a test's entry going away)."""
        self._entries.pop(name, None)

    def names(self) -> tuple[str, ...]:
        """Every known name, built-in or registered."""
        return tuple(dict.fromkeys([*self._modules, *self._entries]))

    def __contains__(self, name: object) -> bool:
        return name in self._entries or name in self._modules

    def get(self, name: str) -> T:
        """The entry called ``name`` (importing its module first if built in); a ConfigError
        listing the known names otherwise."""
        if name not in self._entries and name in self._modules:
            importlib.import_module(self._modules[name])  # registers it
        if name not in self._entries:
            raise ConfigError(f"unknown {self.kind} {name!r}; use one of {', '.join(self.names())}")
        return self._entries[name]
