"""assistron.util.flags: flags typed by the config fields they set, built back into configs."""

import argparse
from dataclasses import dataclass, field
from typing import Literal

import pytest

from assistron.errors import ConfigError
from assistron.util.flags import Flag, add_flags, build, flag_values


@dataclass(frozen=True)
class _Inner:
    steps: int = 8
    mode: Literal["sync", "async"] = "sync"
    floor: int = 5


@dataclass(frozen=True)
class _Outer:
    inner: _Inner = field(default_factory=_Inner)
    rate: float = 1.0
    tags: tuple[str, ...] = ()
    verbose: bool = False
    delay: str | None = None


FLAGS = (
    Flag("--steps", "inner.steps", "steps", None, also=("inner.floor",)),
    Flag("--mode", "inner.mode", "mode", "async"),
    Flag("--rate", "rate", "rate"),
    Flag("--tag", "tags", "a tag"),
    Flag("--verbose", "verbose", "talk"),
    Flag("--delay", "delay", "delay"),
)


def _parse(argv):
    parser = argparse.ArgumentParser()
    add_flags(parser, _Outer, FLAGS)
    return build(_Outer, flag_values(parser.parse_args(argv), FLAGS)), parser


def test_flags_are_typed_by_their_fields_and_build_the_nested_config():
    cfg, _ = _parse(["--steps", "3", "--rate", "0.5", "--tag", "a", "--tag", "b", "--verbose"])
    assert cfg == _Outer(_Inner(steps=3, mode="async", floor=3), 0.5, ("a", "b"), True, None)
    default, parser = _parse([])
    assert default == _Outer(_Inner(mode="async"))  # not given: the field's default
    assert "{sync,async}" in parser.format_help()  # the Literal's values are the choices
    with pytest.raises(SystemExit):
        _parse(["--mode", "later"])
    with pytest.raises(SystemExit):
        _parse(["--steps", "two"])


def test_a_flag_for_a_missing_field_names_it():
    with pytest.raises(ConfigError, match="_Inner has no field 'nope'"):
        add_flags(argparse.ArgumentParser(), _Outer, (Flag("--x", "inner.nope", "x"),))
