"""Command-line flags generated from typed configs: a :class:`Flag` names the field of a
(nested) frozen dataclass it sets (``--seed`` -> ``loop.seed``), and :func:`add_flags` derives
its type, choices and default from that field, so a flag cannot drift from the config it feeds.
:func:`build` turns the parsed values back into the config, nested dataclasses included.

Field types: ``bool`` (a ``store_true`` flag), ``int``,
``float``, ``str``, ``Literal[...]`` (its values are the choices), ``X | None`` (the flag's
value None means "not given": the field keeps its default) and ``tuple[str, ...]`` (a flag
repeated, e.g. ``--camera``). A value that does not parse is argparse's usual one-line error.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from assistron.errors import ConfigError

__all__ = ["Flag", "add_flags", "build", "field_type", "flag_values"]

_FIELD: Any = object()  # "the field's own default"


@dataclasses.dataclass(frozen=True)
class Flag:
    """``flag`` (``--seed``) sets the field at dotted ``path`` (``loop.seed``); ``help`` is its
    help; ``default`` the entry point's default if it differs from the field's; ``also`` more
    fields the same value sets; ``choices`` the accepted values when the field's type does not
    list them (a ``str`` checked against a registry or a tuple); ``metavar`` as argparse's."""

    flag: str
    path: str
    help: str
    default: Any = _FIELD
    also: tuple[str, ...] = ()
    choices: tuple[Any, ...] | None = None
    metavar: str | None = None

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")


def field_type(cls: type, path: str) -> tuple[Any, Any]:
    """The resolved type and the default of the field at dotted ``path`` of dataclass ``cls``."""
    head, _, rest = path.partition(".")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if head not in fields:
        raise ConfigError(f"{cls.__name__} has no field {head!r} (a Flag's path {path!r})")
    if rest:
        return field_type(hints[head], rest)
    f = fields[head]
    default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    return hints[head], default


def _inner(kind: Any) -> Any:
    """``X`` of ``X | None``; ``kind`` otherwise."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(kind) if a is not type(None))
    return kind


def _argument(flag: Flag, kind: Any, default: Any) -> dict[str, Any]:
    """argparse's keyword arguments for ``flag`` on a field of type ``kind``."""
    kind = _inner(kind)
    out: dict[str, Any] = {"dest": flag.dest, "help": flag.help}
    out["default"] = default if flag.default is _FIELD else flag.default
    if kind is bool:
        out["action"] = "store_true"
        return out
    if flag.choices is not None:
        out.update(choices=flag.choices, type=kind if kind in (int, float, str) else None)
    elif typing.get_origin(kind) is typing.Literal:
        out["choices"] = typing.get_args(kind)
    elif typing.get_origin(kind) is tuple:
        out.update(action="append", default=list(out["default"] or ()))
    elif kind in (int, float, str):
        out["type"] = kind
    if flag.metavar:
        out["metavar"] = flag.metavar
    return out


def add_flags(parser: argparse.ArgumentParser, cls: type, flags: Sequence[Flag]) -> None:
    """Add every flag of ``flags`` to ``parser``, typed by its field of ``cls``."""
    for flag in flags:
        kind, default = field_type(cls, flag.path)
        parser.add_argument(flag.flag, **_argument(flag, kind, default))


def flag_values(args: argparse.Namespace, flags: Sequence[Flag]) -> dict[str, Any]:
    """Dotted path -> parsed value of each flag that was given a value (None: not given)."""
    out: dict[str, Any] = {}
    for flag in flags:
        value = getattr(args, flag.dest)
        if value is None:
            continue
        value = tuple(value) if isinstance(value, list) else value
        for path in (flag.path, *flag.also):
            out[path] = value
    return out


def build[T](cls: type[T], values: Mapping[str, Any]) -> T:
    """``cls`` with the fields at the dotted paths of ``values`` set (nested dataclasses built
    from their own values; every other field keeps its default)."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in values.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[head] = value
    hints = typing.get_type_hints(cls)
    for head, sub in nested.items():
        top[head] = build(hints[head], sub)
    return cls(**top)
