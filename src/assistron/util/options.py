"""The one parser of ``?key=value`` spec options (``--robot franka:HOST?dynamics=0.1``,
``--camera wrist=realsense:SERIAL?fps=30``, ``lerobot:PATH?steps=10``): text values are turned
into a frozen dataclass's fields by the fields' declared types, and its help is generated from
the same fields, so a new field is parsed and listed without another line.

Supported field types: ``bool`` (on/off, true/false, yes/no, 1/0), ``int``, ``float``, ``str``,
``Literal[...]`` (one of its values) and ``X | None`` of those (``none`` = None). The dataclass's
own ``__post_init__`` checks ranges; every mistake is a :class:`~assistron.errors.ConfigError`.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any

from assistron.errors import ConfigError

__all__ = ["option_fields", "options_help", "parse_options"]

_TRUE = ("on", "true", "yes", "1")
_FALSE = ("off", "false", "no", "0")


def option_fields(cls: type) -> dict[str, Any]:
    """The option names of dataclass ``cls`` and their resolved types, in declaration order."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def _convert(kind: Any, text: str) -> Any:
    """``text`` as a value of type ``kind``; ValueError if it is not one."""
    args = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        if text.lower() == "none" and type(None) in args:
            return None
        return _convert(next(a for a in args if a is not type(None)), text)
    if typing.get_origin(kind) is typing.Literal:
        for value in args:
            if str(value) == text:
                return value
        raise ValueError(text)
    if kind is bool:
        if text.lower() not in (*_TRUE, *_FALSE):
            raise ValueError(text)
        return text.lower() in _TRUE
    if kind in (int, float, str):
        return kind(text)
    raise TypeError(f"option type {kind!r} is not supported")


def _type_name(kind: Any) -> str:
    if typing.get_origin(kind) is typing.Literal:
        return "|".join(str(v) for v in typing.get_args(kind))
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        return "|".join(_type_name(a) for a in typing.get_args(kind) if a is not type(None))
    return {bool: "on|off"}.get(kind, getattr(kind, "__name__", str(kind)))


def parse_options[T](cls: type[T], options: Mapping[str, str], what: str) -> T:
    """``cls(**options)`` with each text value converted by its field's type. ``what`` names
    the options in errors ("franka option"): an unknown key lists the known ones, a value that
    does not parse names the field's type."""
    known = option_fields(cls)
    values: dict[str, Any] = {}
    for key, text in options.items():
        if key not in known:
            raise ConfigError(f"unknown {what} {key!r}; use {', '.join(known)}")
        try:
            values[key] = _convert(known[key], str(text).strip())
        except ValueError:
            raise ConfigError(
                f"{what} {key}={text!r} is not a valid value ({_type_name(known[key])})"
            ) from None
    return cls(**values)


def options_help(cls: type) -> str:
    """``key=TYPE (default D)`` for every option of ``cls``, comma-separated."""
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    parts = []
    for name, kind in option_fields(cls).items():
        default = defaults[name]
        shown = ("on" if default else "off") if isinstance(default, bool) else default
        parts.append(f"{name}={_type_name(kind)} (default {shown})")
    return ", ".join(parts)
