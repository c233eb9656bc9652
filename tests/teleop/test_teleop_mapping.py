"""Gamepad map: deadzone, signs, triggers, buttons, TOML loading and its errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from assistron.teleop.mapping import (
    DEFAULT_MAP,
    GRIPPER_CLOSE,
    GRIPPER_OPEN,
    AxisMap,
    GamepadMap,
    GamepadMapError,
    axes_from_controls,
    default_map_path,
    gamepad_map_from_dict,
    load_gamepad_map,
    neutral_frame,
    radial_deadzone,
    twist_from_axes,
)

V, W = DEFAULT_MAP.max_linear_speed, DEFAULT_MAP.max_angular_speed


def raw(**axes: float) -> list[float]:
    """Raw SDL axes of the default Xbox layout, triggers released unless given."""
    a = [0.0, 0.0, -1.0, 0.0, 0.0, -1.0]
    idx = {"lx": 0, "ly": 1, "lt": 2, "rx": 3, "ry": 4, "rt": 5}
    for k, v in axes.items():
        a[idx[k]] = v
    return a


def btn(*pressed: int) -> list[int]:
    b = [0] * 11
    for i in pressed:
        b[i] = 1
    return b


def test_default_indices_are_sdl2_xbox360() -> None:
    m = DEFAULT_MAP
    assert (m.axes.left_x, m.axes.left_y, m.axes.left_trigger) == (0, 1, 2)
    assert (m.axes.right_x, m.axes.right_y, m.axes.right_trigger) == (3, 4, 5)
    b = m.buttons
    assert (b.a, b.b, b.x, b.y, b.lb, b.rb) == (0, 1, 2, 3, 4, 5)
    assert (m.min_axes, m.min_buttons) == (6, 6)


def test_neutral_pad_is_exactly_idle() -> None:
    twist, grip, talk = twist_from_axes(raw(), btn())
    assert np.array_equal(twist, np.zeros(6)) and grip is None and talk is False
    assert not np.signbit(twist).any()  # no -0.0


def test_stick_directions_and_signs() -> None:
    # SDL: up is -1 on the vertical axes.
    t, _, _ = twist_from_axes(raw(ly=-1.0), btn())
    np.testing.assert_allclose(t, [V, 0, 0, 0, 0, 0], atol=1e-12)  # left up -> +x
    t, _, _ = twist_from_axes(raw(lx=1.0), btn())
    np.testing.assert_allclose(t, [0, -V, 0, 0, 0, 0], atol=1e-12)  # left right -> -y
    t, _, _ = twist_from_axes(raw(rx=1.0), btn())
    np.testing.assert_allclose(t, [0, 0, 0, W, 0, 0], atol=1e-12)  # right right -> +roll
    t, _, _ = twist_from_axes(raw(ry=-1.0), btn())
    np.testing.assert_allclose(t, [0, 0, 0, 0, W, 0], atol=1e-12)  # right up -> +pitch


def test_triggers_and_bumpers() -> None:
    t, _, _ = twist_from_axes(raw(), btn(4))  # LB
    np.testing.assert_allclose(t, [0, 0, V, 0, 0, 0])
    t, _, _ = twist_from_axes(raw(lt=1.0), btn())  # LT fully pressed
    np.testing.assert_allclose(t, [0, 0, -V, 0, 0, 0])
    t, _, _ = twist_from_axes(raw(), btn(5))  # RB
    np.testing.assert_allclose(t, [0, 0, 0, 0, 0, W])
    t, _, _ = twist_from_axes(raw(rt=1.0), btn())  # RT
    np.testing.assert_allclose(t, [0, 0, 0, 0, 0, -W])
    # Half trigger travel (raw 0.0) is proportional after the rescaled trigger deadzone.
    t, _, _ = twist_from_axes(raw(lt=0.0), btn())
    dz = DEFAULT_MAP.trigger_deadzone
    assert t[2] == pytest.approx(-V * (0.5 - dz) / (1 - dz))
    # Bumper and full trigger cancel.
    t, _, _ = twist_from_axes(raw(lt=1.0), btn(4))
    assert t[2] == 0.0
    # Inside the trigger deadzone: nothing.
    t, _, _ = twist_from_axes(raw(lt=-1.0 + 2 * dz * 0.9), btn())
    assert t[2] == 0.0


def test_buttons_gripper_and_talk() -> None:
    assert twist_from_axes(raw(), btn(0))[1] == GRIPPER_CLOSE  # A grasps
    assert twist_from_axes(raw(), btn(1))[1] == GRIPPER_OPEN  # B releases
    assert twist_from_axes(raw(), btn(0, 1))[1] is None  # both: ambiguous, ignored
    assert twist_from_axes(raw(), btn(2))[2] is True  # X: talk
    assert twist_from_axes(raw(), btn(3))[1:] == (None, False)  # Y unused
    # Buttons do not move the arm.
    assert not np.any(twist_from_axes(raw(), btn(0, 2))[0])


def test_radial_deadzone_rescaled() -> None:
    dz = DEFAULT_MAP.deadzone
    assert radial_deadzone(0.1, 0.1, dz) == (0.0, 0.0)  # |s| = 0.141 < 0.15
    x, y = radial_deadzone(0.0, dz + 0.5 * (1 - dz), dz)
    assert x == 0.0 and y == pytest.approx(0.5)  # halfway between rim and deadzone -> 0.5
    # Radial, not per-axis: a diagonal with small components but |s| > dz passes.
    x, y = radial_deadzone(0.12, 0.12, dz)
    assert x > 0 and y > 0 and x == pytest.approx(y)
    # Corners of a square gate are clipped to the unit disc.
    x, y = radial_deadzone(1.0, 1.0, dz)
    assert math.hypot(x, y) == pytest.approx(1.0)


def test_small_drift_is_idle() -> None:
    t, _, _ = twist_from_axes(raw(lx=0.08, ly=-0.09, rx=-0.1, ry=0.05), btn())
    assert not np.any(t)


@given(
    st.lists(st.floats(-1, 1, allow_nan=False), min_size=6, max_size=6),
    st.lists(st.integers(0, 1), min_size=11, max_size=11),
)
def test_speed_limits_hold_for_any_reading(axes: list[float], buttons: list[int]) -> None:
    t, _, _ = twist_from_axes(axes, buttons)
    assert np.linalg.norm(t[:3]) <= V * (1 + 1e-12)
    assert np.linalg.norm(t[3:]) <= W * (1 + 1e-12)


@given(
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    st.floats(0, 1),
    st.floats(0, 1),
)
def test_axes_from_controls_roundtrip(left, right, lt, rt) -> None:  # type: ignore[no-untyped-def]
    """Controls -> raw frame -> twist equals the twist computed directly from the controls."""
    axes, buttons = axes_from_controls(left, right, lt, rt)
    t, _, _ = twist_from_axes(axes, buttons)
    m = DEFAULT_MAP
    lr, lf = radial_deadzone(*left, m.deadzone)
    rr, rf = radial_deadzone(*right, m.deadzone)
    from assistron.teleop.mapping import trigger_value

    lin = np.array([lf, -lr, -trigger_value(axes[2], m)]) * V
    ang = np.array([rr, rf, -trigger_value(axes[5], m)]) * W
    for part, lim in ((lin, V), (ang, W)):
        n = np.linalg.norm(part)
        if n > lim:
            part *= lim / n
    np.testing.assert_allclose(t, np.concatenate([lin, ang]), atol=1e-12)


def test_view_yaw_rotates_sticks_about_z() -> None:
    m = GamepadMap(view_yaw_deg=180.0)  # operator facing the robot
    t, _, _ = twist_from_axes(raw(ly=-1.0), btn(4), m)
    np.testing.assert_allclose(t[:3], [-V / math.sqrt(2), 0, V / math.sqrt(2)], atol=1e-12)


def test_sign_flip() -> None:
    m = gamepad_map_from_dict({"signs": {"left_y": 1}})
    t, _, _ = twist_from_axes(raw(ly=-1.0), btn(), m)
    assert t[0] == pytest.approx(-V)


def test_too_short_reading_is_an_error() -> None:
    with pytest.raises(IndexError, match="needs 6 axes"):
        twist_from_axes([0.0] * 4, btn())
    with pytest.raises(IndexError, match="needs 6 buttons"):
        twist_from_axes(raw(), [0, 0])
    with pytest.raises(ValueError, match="non-finite"):
        twist_from_axes(raw(lx=float("nan")), btn())


def test_packaged_toml_equals_defaults() -> None:
    assert load_gamepad_map(default_map_path()) == DEFAULT_MAP


def test_toml_remap(tmp_path: Path) -> None:
    p = tmp_path / "xinput.toml"
    p.write_text(
        'name = "XInput Controller"\nmax_linear_speed = 0.1\n'
        "[axes]\nright_x = 2\nright_y = 3\nleft_trigger = 4\nright_trigger = 5\n"
        "[buttons]\nlb = 9\n"
    )
    m = load_gamepad_map(p)
    assert m.name == "XInput Controller" and m.max_linear_speed == 0.1
    assert m.axes == AxisMap(0, 1, 4, 2, 3, 5)
    assert m.buttons.lb == 9 and m.buttons.a == 0 and m.min_buttons == 10
    axes = [0.0, 0.0, 0.0, -1.0, -1.0, -1.0]  # right stick up on axis 3
    t, _, _ = twist_from_axes(axes, btn(9), m)
    np.testing.assert_allclose(t, [0, 0, 0.1, 0, W, 0], atol=1e-12)
    # [gamepad] table form is accepted too.
    p.write_text('[gamepad]\nname = "pad"\ndeadzone = 0.2\n')
    assert load_gamepad_map(p).deadzone == 0.2


@pytest.mark.parametrize(
    ("text", "msg"),
    [
        ("speed = 1.0\n", "unknown key 'speed'"),
        ("[axes]\nleft_z = 3\n", r"unknown key\(s\) \['left_z'\] in \[axes\]"),
        ("[buttons]\na = -1\n", "index must be an int in 0..63"),
        ("[buttons]\na = 64\n", "index must be an int in 0..63"),
        ("[axes]\nleft_x = 1.5\n", "index must be an integer"),
        ("[axes]\nleft_x = true\n", "index must be an integer"),
        ("[signs]\nleft_x = 2\n", "sign must be"),
        ("deadzone = 1.0\n", r"deadzone must be in \[0, 1\)"),
        ("max_angular_speed = -1\n", "max_angular_speed must be a positive"),
        ('max_linear_speed = "fast"\n', "must be a number"),
        ("axes = 3\n", r"\[axes\] must be a table"),
        ("[axes\n", "invalid TOML"),
    ],
)
def test_toml_errors(tmp_path: Path, text: str, msg: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(GamepadMapError, match=msg) as exc:
        load_gamepad_map(p)
    assert str(p) in str(exc.value)  # the error names the file


def test_neutral_frame() -> None:
    axes, buttons = neutral_frame()
    assert axes == [0.0, 0.0, -1.0, 0.0, 0.0, -1.0] and buttons == [0] * 6


def test_duplicate_indices_rejected() -> None:
    with pytest.raises(GamepadMapError, match="share an axis"):
        gamepad_map_from_dict({"axes": {"left_trigger": 0}})
    with pytest.raises(GamepadMapError, match="used buttons share"):
        gamepad_map_from_dict({"buttons": {"a": 1}})
    gamepad_map_from_dict({"buttons": {"y": 0}})  # Y is unused: may alias


def test_map_file_fixes_found_by_fuzzing(tmp_path: Path) -> None:
    """tests/fuzz/test_fuzz_gamepad_map.py found these: other exceptions escaped, or a map
    loaded whose full stick gave a zero twist (speed overflow) or NaN (trigger span overflow)."""
    from assistron.errors import MissingFileError, UserError

    p = tmp_path / "pad.toml"
    p.write_text("max_angular_speed = 1e200\n")
    with pytest.raises(GamepadMapError, match="max_angular_speed must be a positive finite"):
        load_gamepad_map(p)
    p.write_text("trigger_rest = -1e308\ntrigger_full = 1e308\n")
    with pytest.raises(GamepadMapError, match="differ by a finite amount"):
        load_gamepad_map(p)
    p.write_bytes(b"name = '\xe9'\n")  # latin-1, not UTF-8: was a UnicodeDecodeError
    with pytest.raises(GamepadMapError, match="not UTF-8"):
        load_gamepad_map(p)
    p.write_text("view_yaw_deg = 1" + "0" * 320 + "\n")  # was an OverflowError
    with pytest.raises(GamepadMapError, match="number too large"):
        load_gamepad_map(p)
    with pytest.raises(MissingFileError, match="no gamepad map"):
        load_gamepad_map(tmp_path / "none.toml")
    with pytest.raises(GamepadMapError, match="cannot read"):
        load_gamepad_map(tmp_path)  # a folder
    assert issubclass(GamepadMapError, UserError) and issubclass(GamepadMapError, ValueError)
    p.write_text("max_linear_speed = 10.0\n")  # the documented upper bound is accepted
    assert load_gamepad_map(p).max_linear_speed == 10.0
