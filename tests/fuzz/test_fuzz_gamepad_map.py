"""Fuzzing the gamepad TOML map (``assistron.teleop.mapping.load_gamepad_map``).

Properties, for any file: loading either raises :class:`GamepadMapError` (a ``ConfigError``)
whose message names the file, or returns a map that (a) holds exactly the values the file gave
(defaults elsewhere), (b) has only finite values in the documented ranges, and (c) turns full
stick/trigger deflections into exactly the configured speed limits (no overflow to a zero or NaN
twist). A file of documented-valid values is always accepted.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistron.errors import ConfigError, UserError
from assistron.teleop.mapping import (
    AXIS_NAMES,
    BUTTON_NAMES,
    DEFAULT_MAP,
    MAX_INDEX,
    MAX_SPEED_LIMIT,
    SAFETY_BUTTONS,
    SIGNED_AXES,
    GamepadMap,
    GamepadMapError,
    axes_from_controls,
    default_map_path,
    load_gamepad_map,
    neutral_frame,
    twist_from_axes,
)

TRIED: Counter[str] = Counter()
"""Inputs tried per property (read by ``benchmarks/fuzz.py``)."""

FUZZ = settings(settings.get_profile("assistron-fuzz"))
TOP_FLOATS = (
    "deadzone",
    "trigger_deadzone",
    "trigger_rest",
    "trigger_full",
    "max_linear_speed",
    "max_angular_speed",
    "view_yaw_deg",
)
SECTIONS = {"axes": AXIS_NAMES, "buttons": BUTTON_NAMES + SAFETY_BUTTONS, "signs": SIGNED_AXES}
DEFAULT_TEXT = default_map_path().read_text()

# ------------------------------------------------------------------ a tiny TOML writer

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _string(s: str) -> str:
    # JSON's escapes are TOML's, except that TOML wants non-BMP characters raw (not as surrogate
    # pairs) and DEL escaped.
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _string(k)


def toml_value(v: Any) -> str:
    """TOML for a scalar, array or inline table (floats keep nan/inf, ints any size)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_doc(doc: dict[str, Any]) -> str:
    """A TOML document: scalars first, then ``[table]`` sections for dict values."""
    lines = [f"{_key(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{_key(k)}]")
            lines += [f"{_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ strategies

TEXT = st.text(st.characters(exclude_categories=("Cs",)), max_size=12)
SCALARS = (
    st.integers(-(2**70), 2**70)
    | st.integers(-3, MAX_INDEX + 3)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.15, 0.999999, 1e308, -1e308, 5e-324, 10.0, 10.5])
    | st.booleans()
    | TEXT
)
VALUES = st.recursive(
    SCALARS, lambda c: st.lists(c, max_size=3) | st.dictionaries(TEXT, c, max_size=3), max_leaves=6
)
TOP_KEYS = st.sampled_from([*TOP_FLOATS, "name", "gamepad", "speed", "Deadzone"])


@st.composite
def any_docs(draw: st.DrawFn) -> dict[str, Any]:
    """Documents over the real key names (and a few wrong ones) with arbitrary values."""
    doc: dict[str, Any] = {}
    for key in draw(st.lists(TOP_KEYS, max_size=5, unique=True)):
        doc[key] = draw(SCALARS if draw(st.booleans()) else VALUES)
    for sec, names in SECTIONS.items():
        if draw(st.booleans()):
            keys = draw(
                st.lists(st.sampled_from([*names, "zz", "left_z"]), max_size=4, unique=True)
            )
            doc[sec] = {k: draw(SCALARS) for k in keys}
    if draw(st.integers(0, 9)) == 0:
        doc[draw(st.sampled_from(list(SECTIONS)))] = draw(SCALARS)  # a table given as a scalar
    return doc


@st.composite
def valid_docs(draw: st.DrawFn) -> dict[str, Any]:
    """Documents whose every value lies in the documented ranges."""
    doc: dict[str, Any] = {}
    finite = {"allow_nan": False, "allow_infinity": False}
    if draw(st.booleans()):
        doc["name"] = draw(TEXT)
    for key in ("deadzone", "trigger_deadzone"):
        if draw(st.booleans()):
            doc[key] = draw(st.floats(0.0, 1.0, exclude_max=True, **finite))
    for key in ("max_linear_speed", "max_angular_speed"):
        if draw(st.booleans()):
            doc[key] = draw(st.floats(0.0, MAX_SPEED_LIMIT, exclude_min=True, **finite))
    if draw(st.booleans()):
        rest = draw(st.floats(-1e6, 1e6, **finite))
        full = draw(st.floats(-1e6, 1e6, **finite).filter(lambda f: f != rest))
        doc["trigger_rest"], doc["trigger_full"] = rest, full
    if draw(st.booleans()):
        doc["view_yaw_deg"] = draw(st.floats(-1e6, 1e6, **finite))
    if draw(st.booleans()):
        idx = draw(st.lists(st.integers(0, MAX_INDEX), min_size=6, max_size=6, unique=True))
        doc["axes"] = dict(zip(AXIS_NAMES, idx, strict=True))
    if draw(st.booleans()):
        names = BUTTON_NAMES + SAFETY_BUTTONS  # all distinct (y may not clash with e-stop)
        idx = draw(
            st.lists(
                st.integers(0, MAX_INDEX), min_size=len(names), max_size=len(names), unique=True
            )
        )
        doc["buttons"] = dict(zip(names, idx, strict=True))
    if draw(st.booleans()):
        doc["signs"] = {n: draw(st.sampled_from([1, -1, 1.0, -1.0])) for n in SIGNED_AXES}
    if draw(st.booleans()):  # the [gamepad] table form of the top-level scalars
        top = {k: v for k, v in doc.items() if k not in SECTIONS}
        doc = {k: v for k, v in doc.items() if k in SECTIONS} | {"gamepad": top}
    return doc


@st.composite
def mutated_default(draw: st.DrawFn) -> bytes:
    """The packaged ``default_map.toml`` with a few random edits (bytes, may break UTF-8)."""
    data = bytearray(DEFAULT_TEXT.encode())
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "insert", "replace_number", "dup_line", "byte"]))
        pos = draw(st.integers(0, len(data)))
        if op == "delete":
            del data[pos : pos + draw(st.integers(1, 40))]
        elif op == "insert":
            data[pos:pos] = draw(st.sampled_from(list(map(str.encode, TOKENS))))
        elif op == "replace_number":
            nums = list(re.finditer(rb"-?\d+(\.\d+)?", bytes(data)))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                data[m.start() : m.end()] = draw(st.sampled_from(list(map(str.encode, TOKENS))))
        elif op == "dup_line":
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])
            data = bytearray(b"\n".join(lines))
        else:
            data[pos:pos] = bytes([draw(st.integers(0, 255))])
    return bytes(data)


TOKENS = [
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "99999999999999999999999",
    "0",
    "-1",
    "64",
    "1.5",
    "true",
    '"x"',
    "[",
    "]",
    "{",
    "=",
    "\n",
    "[axes]",
    "[[axes]]",
    "#",
    "'",
    '"""',
    "0x10",
    "1_000",
    "1979-05-27",
    "\x00",
    "\ufeff",
    "[1, 2]",
    "{a = 1}",
]


# ------------------------------------------------------------------ the properties


def _write(tmp: Path, data: bytes | str) -> Path:
    p = tmp / "pad.toml"
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    return p


def check_map(m: GamepadMap) -> None:
    """Invariants of an accepted map: documented ranges, and the twist reaches its limits."""
    for n in TOP_FLOATS:
        assert math.isfinite(getattr(m, n)), n
    assert 0.0 <= m.deadzone < 1.0 and 0.0 <= m.trigger_deadzone < 1.0
    assert 0.0 < m.max_linear_speed <= MAX_SPEED_LIMIT
    assert 0.0 < m.max_angular_speed <= MAX_SPEED_LIMIT
    assert math.isfinite(m.trigger_full - m.trigger_rest) and m.trigger_full != m.trigger_rest
    for n in SIGNED_AXES:
        assert getattr(m.signs, n) in (1.0, -1.0)
    axes = [getattr(m.axes, n) for n in AXIS_NAMES]
    assert len(set(axes)) == 6 and all(0 <= i <= MAX_INDEX for i in axes)
    twist, grip, talk = twist_from_axes(*neutral_frame(m), m)
    assert np.array_equal(twist, np.zeros(6)) and grip is None and not talk
    v, w = m.max_linear_speed, m.max_angular_speed
    for kwargs, part, limit in (
        ({"left": (1.0, 0.0)}, slice(0, 3), v),
        ({"left": (0.0, -1.0)}, slice(0, 3), v),
        ({"right": (0.0, 1.0)}, slice(3, 6), w),
        ({"pressed": ("lb",)}, slice(0, 3), v),
    ):
        t, _, _ = twist_from_axes(*axes_from_controls(gmap=m, **kwargs), m)
        assert np.isfinite(t).all()
        assert np.linalg.norm(t[part]) == pytest.approx(limit, rel=1e-9), kwargs
    t, _, _ = twist_from_axes(*axes_from_controls(left_trigger=1.0, right_trigger=1.0, gmap=m), m)
    assert t[2] == pytest.approx(-v, rel=1e-9) and t[5] == pytest.approx(-w, rel=1e-9)


def check_load(path: Path) -> GamepadMap | None:
    """Load ``path``: a GamepadMapError naming the file, or a map satisfying :func:`check_map`."""
    try:
        m = load_gamepad_map(path)
    except GamepadMapError as exc:
        assert isinstance(exc, ConfigError) and isinstance(exc, UserError)
        assert str(path) in str(exc) and len(str(exc)) > len(str(path)) + 5
        return None
    check_map(m)
    return m


def expected_from(doc: dict[str, Any]) -> GamepadMap:
    """What an accepted ``doc`` must load as: its values over the defaults."""
    flat = dict(doc)
    flat.update(flat.pop("gamepad", {}))
    kw: dict[str, Any] = {}
    for f in fields(GamepadMap):
        if f.name in flat and f.name in SECTIONS:
            kw[f.name] = type(getattr(DEFAULT_MAP, f.name))(
                **{**vars(getattr(DEFAULT_MAP, f.name)), **flat[f.name]}
            )
        elif f.name in flat:
            kw[f.name] = flat[f.name]
    return GamepadMap(**kw)


@FUZZ
@given(doc=any_docs())
def test_any_document_is_rejected_or_loaded_exactly(tmp_path_factory, doc) -> None:
    TRIED["any_document"] += 1
    path = _write(tmp_path_factory.mktemp("g"), toml_doc(doc))
    m = check_load(path)
    if m is not None:
        assert m == expected_from(doc)


@FUZZ
@given(doc=valid_docs())
def test_documented_valid_values_are_accepted_exactly(tmp_path_factory, doc) -> None:
    TRIED["valid_document"] += 1
    path = _write(tmp_path_factory.mktemp("g"), toml_doc(doc))
    m = load_gamepad_map(path)
    check_map(m)
    assert m == expected_from(doc)


@FUZZ
@given(data=mutated_default())
def test_mutated_default_file(tmp_path_factory, data) -> None:
    TRIED["mutated_default"] += 1
    check_load(_write(tmp_path_factory.mktemp("g"), data))


@FUZZ
@given(data=st.binary(max_size=400) | st.text(max_size=200).map(str.encode))
def test_random_bytes(tmp_path_factory, data) -> None:
    TRIED["random_bytes"] += 1
    check_load(_write(tmp_path_factory.mktemp("g"), data))


@pytest.mark.parametrize(
    ("data", "msg"),
    [
        (b'name = "\xff"\n', "not UTF-8"),
        ("a = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
        ("deadzone = 1" + "0" * 400 + "\n", "number too large"),
        ("trigger_rest = 9007199254740993\n", "too large to be represented exactly"),
        ("max_linear_speed = 1e308\n", "max_linear_speed must be a positive finite number <= 10"),
        ("trigger_rest = -1e308\ntrigger_full = 1e308\n", "differ by a finite amount"),
        ("deadzone = nan\n", r"deadzone must be in \[0, 1\)"),
    ],
)
def test_findings_are_clear_errors(tmp_path, data, msg) -> None:
    """The inputs that escaped as other exceptions or loaded as broken maps before the fixes."""
    path = _write(tmp_path, data)
    with pytest.raises(GamepadMapError, match=msg) as exc:
        load_gamepad_map(path)
    assert str(path) in str(exc.value)
