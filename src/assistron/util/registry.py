"""The one registry of named plug-ins: every kind of thing a user or a config names by a string
(policy and robot backends, robot specs, action spaces, methods, blenders, IK solvers, devices,
cameras, scene objects, sub-tasks, fidelity methods, sweep executors) is a :class:`Registry`.

Contract: an entry is registered once under a name (the same or an equal entry again is a
no-op; a different one is refused); a *built-in* entry may instead name the module whose import
registers it (and its one-line help), imported on first use, so a default never pays for what
another backend imports (lerobot, Ray, franky). Help text (``--help``, spec help) and the
"unknown X" errors are generated from the entries, never written by hand, so a new entry shows
up in both.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Iterator, Mapping
from typing import Any, ClassVar

from assistron.errors import ConfigError

__all__ = ["Registry"]


class Registry[T]:
    """``kind``: what the entries are, for messages ("policy backend"); ``modules``: built-in
    names -> the module whose import registers each, or ``(module, help)``."""

    _every: ClassVar[list[Registry[Any]]] = []

    def __init__(self, kind: str, modules: Mapping[str, str | tuple[str, str]] | None = None):
        self.kind = kind
        self._entries: dict[str, T] = {}
        self._helps: dict[str, str] = {}
        self._modules: dict[str, str] = {}
        for name, where in (modules or {}).items():
            module, help_text = (where, "") if isinstance(where, str) else where
            self._modules[name] = module
            if help_text:
                self._helps[name] = help_text
        Registry._every.append(self)

    @classmethod
    def every(cls) -> tuple[Registry[Any], ...]:
        """Every registry made so far (one per kind of plug-in, plus any a test makes)."""
        return tuple(cls._every)

    def register(self, name: str, help: str | None = None) -> Callable[[T], T]:
        """Decorator: ``entry`` is the one called ``name`` (``help``: its one-line help)."""

        def deco(entry: T) -> T:
            return self.add(name, entry, help)

        return deco

    def add(self, name: str, entry: T, help: str | None = None) -> T:
        """Register ``entry`` as ``name``; the same (or an equal) entry again is a no-op."""
        if name in self._entries and not _same(self._entries[name], entry):
            raise ValueError(f"a {self.kind} named {name!r} is already registered")
        self._entries[name] = entry
        if help:
            self._helps[name] = help
        return entry

    def remove(self, name: str) -> None:
        """Forget a registered entry (a plugin or a test's entry going away)."""
        self._entries.pop(name, None)
        if name not in self._modules:
            self._helps.pop(name, None)

    def names(self) -> tuple[str, ...]:
        """Every known name, built-in or registered, in registration order."""
        return tuple(dict.fromkeys([*self._modules, *self._entries]))

    def __contains__(self, name: object) -> bool:
        return name in self._entries or name in self._modules

    def items(self) -> Iterator[tuple[str, T]]:
        """The registered (name, entry) pairs (built-ins not yet imported are left out)."""
        return iter(list(self._entries.items()))

    def get(self, name: str) -> T:
        """The entry called ``name`` (importing its module first if built in); a ConfigError
        listing the known names otherwise."""
        if name not in self._entries and name in self._modules:
            importlib.import_module(self._modules[name])  # registers it
        if name not in self._entries:
            raise self.unknown(name)
        return self._entries[name]

    def unknown(self, name: object, hint: str = "") -> ConfigError:
        """The error for a name that is not registered, listing the known ones."""
        return ConfigError(
            f"unknown {self.kind} {name!r}; use one of {', '.join(self.names())}{hint}"
        )

    def describe(self, name: str) -> str:
        """One line about ``name``: its registered help, else the entry's ``help`` attribute,
        else the first line of its docstring (a function or class); "" if none."""
        if name in self._helps:
            return self._helps[name]
        entry = self._entries.get(name)
        text = getattr(entry, "help", None)
        if isinstance(text, str) and text:
            return text
        if inspect.isclass(entry) or inspect.isroutine(entry):
            doc = inspect.getdoc(entry) or ""
            return doc.split("\n\n")[0].split(". ")[0].replace("\n", " ").rstrip(".")
        return ""

    def help_text(self, default: str | None = None) -> str:
        """``kind: a (what a is), b (what b is)`` for ``--help``; ``default`` marked."""
        parts = []
        for name in self.names():
            what = self.describe(name)
            mark = ", default" if name == default else ""
            parts.append(f"{name} ({what}{mark})" if what or mark else name)
        return f"{self.kind}: {', '.join(parts)}"


def _same(a: object, b: object) -> bool:
    """``a`` is ``b`` or equal to it (an equality that cannot be decided is "not the same")."""
    try:
        return a is b or bool(a == b)
    except (TypeError, ValueError):  # e.g. numpy arrays in a dataclass's fields
        return False
