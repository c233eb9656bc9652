"""assistron.util.options: ``?key=value`` text parsed by the dataclass's field types."""

from dataclasses import dataclass
from typing import Literal

import pytest

from assistron.errors import ConfigError
from assistron.util.options import options_help, parse_options


@dataclass(frozen=True)
class _Opts:
    rate: float = 1.0
    count: int = 2
    on: bool = True
    mode: Literal["a", "b"] = "a"
    name: str = "x"
    limit: float | None = None


def test_each_field_is_parsed_by_its_type():
    o = parse_options(
        _Opts, {"rate": "0.5", "count": "3", "on": "off", "mode": "b", "limit": "none"}, "opt"
    )
    assert o == _Opts(rate=0.5, count=3, on=False, mode="b", limit=None)
    assert parse_options(_Opts, {"limit": "2", "on": "YES"}, "opt") == _Opts(limit=2.0, on=True)
    assert parse_options(_Opts, {}, "opt") == _Opts()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"speed": "1"}, "unknown opt 'speed'; use rate, count, on, mode, name, limit"),
        ({"count": "2.5"}, r"opt count='2.5' is not a valid value \(int\)"),
        ({"on": "maybe"}, r"opt on='maybe' is not a valid value \(on\|off\)"),
        ({"mode": "c"}, r"opt mode='c' is not a valid value \(a\|b\)"),
        ({"rate": "fast"}, r"\(float\)"),
    ],
)
def test_a_mistake_is_a_config_error_naming_the_fix(options, message):
    with pytest.raises(ConfigError, match=message):
        parse_options(_Opts, options, "opt")


def test_the_help_lists_every_field_with_its_type_and_default():
    assert options_help(_Opts) == (
        "rate=float (default 1.0), count=int (default 2), on=on|off (default on), "
        "mode=a|b (default a), name=str (default x), limit=float (default None)"
    )
