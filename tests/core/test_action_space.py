"""Action spaces against closed forms: DROID's 1.0 = 0.2 rad per 15 Hz step = 3 rad/s, its
max-norm limit, the gripper binarized at 0.5, the speed factor, and the user's command
converted to model units and back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assistron.core.action_space import (
    DROID_RAD_PER_S,
    action_space_names,
    check_speed,
    get_action_space,
    measurement_gain,
    to_model_units,
    to_robot_units,
)
from assistron.core.interfaces import ActionLayout
from assistron.core.measurement import AffineNormalizer, robot_unit_normalizer
from assistron.errors import ConfigError


def droid_action(joints, gripper=0.0) -> np.ndarray:
    return np.array([[*joints, gripper]], dtype=np.float64)


def test_a_droid_action_of_one_on_one_joint_is_three_rad_per_s():
    assert DROID_RAD_PER_S == 0.2 * 15  # DROID's max joint delta per step x its control rate
    for j in range(7):
        joints = np.zeros(7)
        joints[j] = 1.0
        want = np.zeros(8)
        want[j] = 3.0
        np.testing.assert_array_equal(to_robot_units(droid_action(joints), "droid")[0], want)
    half = to_robot_units(droid_action([-0.5, 0, 0, 0, 0, 0, 0.25]), "droid")[0]
    np.testing.assert_array_equal(half[:7], [-1.5, 0, 0, 0, 0, 0, 0.75])  # linear below 1


def test_droid_max_norm_keeps_the_direction():
    got = to_robot_units(droid_action([2.0, 0.5, 0, 0, 0, 0, -1.0]), "droid")[0]
    np.testing.assert_array_equal(got[:7], [3.0, 0.75, 0, 0, 0, 0, -1.5])  # v / max|v| * 3
    # each step of a chunk on its own; a step inside [-1, 1] is untouched
    chunk = np.array([[0.5, -0.25, 0, 0, 0, 0, 0, 0], [0, -4.0, 1.0, 0, 0, 0, 0, 0]])
    out = to_robot_units(chunk, "droid")
    np.testing.assert_array_equal(out[0, :7], [1.5, -0.75, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(out[1, :7], [0, -3.0, 0.75, 0, 0, 0, 0])
    assert np.abs(out[:, :7]).max() <= 3.0


def test_droid_gripper_is_binarized_at_one_half_and_rad_per_s_is_the_identity():
    grip = [
        to_robot_units(droid_action(np.zeros(7), g), "droid")[0, 7]
        for g in (-0.3, 0.0, 0.5, 0.5000001, 0.9, 1.7)
    ]
    assert grip == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]  # > 0.5 closes (openpi's DROID client)
    chunk = np.random.default_rng(0).normal(size=(15, 8))
    assert to_robot_units(chunk, "joint_velocity") is chunk  # bit for bit, not even a copy
    np.testing.assert_array_equal(to_robot_units(chunk, "joint_velocity", 0.5)[:, 7], chunk[:, 7])


def test_the_speed_factor_scales_the_joints_only():
    a = droid_action([1.0, -0.4, 0, 0, 0, 0, 0], gripper=0.8)
    third = to_robot_units(a, "droid", speed=1 / 3)[0]  # the paper authors' deployment: v rad/s
    np.testing.assert_allclose(third[:7], [1.0, -0.4, 0, 0, 0, 0, 0], rtol=1e-15)
    assert third[7] == 1.0
    chunk = np.ones((2, 8))
    np.testing.assert_array_equal(
        to_robot_units(chunk, "joint_velocity", 0.25), [[0.25] * 7 + [1.0]] * 2
    )


def test_the_users_command_converted_and_executed_is_the_command():
    rng = np.random.default_rng(1)
    for space, speed in [
        ("droid", 1.0),
        ("droid", 1 / 3),
        ("joint_velocity", 1.0),
        ("joint_velocity", 0.4),
    ]:
        g = get_action_space(space).joint_gain * speed
        qd = rng.uniform(-0.9 * g, 0.9 * g, (5, 7))  # below DROID's saturation
        u = np.concatenate([qd, np.zeros((5, 1))], axis=1)
        u_model, var_model = to_model_units(u, np.full(8, 0.005), space, speed)
        np.testing.assert_allclose(u_model[:, :7], qd / g, rtol=1e-15)
        np.testing.assert_allclose(var_model[0, :7], 0.005 / g**2, rtol=1e-15)
        assert var_model[0, 7] == 0.005  # the gripper's unit is the same
        back = to_robot_units(u_model, space, speed)
        np.testing.assert_allclose(back, u, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(measurement_gain("droid", 0.5), [1.5] * 7 + [1.0])
    _, var = to_model_units(np.zeros(8), np.array([np.inf] * 7 + [0.01]), "droid")
    assert np.isinf(var[:7]).all() and var[7] == 0.01  # unmeasured stays unmeasured


def test_the_normalizer_composed_with_the_action_space_is_the_closed_form():
    stats = AffineNormalizer(torch.linspace(-0.2, 0.3, 8), torch.linspace(0.5, 1.2, 8))
    speed = 0.5
    composed = robot_unit_normalizer(stats, "droid", speed, 8)
    gain = torch.tensor([3.0 * speed] * 7 + [1.0], dtype=torch.float64)
    x = torch.randn(4, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    want = stats.normalize(x / gain)
    torch.testing.assert_close(composed.normalize(x), want, rtol=1e-14, atol=1e-15)
    torch.testing.assert_close(composed.scale, stats.scale / gain, rtol=1e-15, atol=0)
    assert robot_unit_normalizer(stats, "joint_velocity", 1.0, 8) is stats  # untouched
    assert robot_unit_normalizer(None, "joint_velocity", 1.0, 8) is None


def test_bad_names_and_values_name_the_choices():
    assert set(action_space_names()) >= {"joint_velocity", "droid"}
    with pytest.raises(ConfigError, match="joint_velocity, droid"):
        get_action_space("droid_velocity")
    for bad in (0, -1, 1.5, float("nan"), float("inf"), "fast", None):
        with pytest.raises(ConfigError, match=r"\(0, 1\]"):
            check_speed(bad)
    assert check_speed("0.5") == 0.5
    with pytest.raises(ConfigError, match="use one of"):
        to_robot_units(np.zeros((1, 8)), "radians")
    with pytest.raises(ValueError, match="7 joints \\+ gripper"):
        to_robot_units(np.zeros((1, 7)), "droid")


def test_the_layout_declares_and_validates_its_action_space():
    default = ActionLayout()
    assert (default.action_space, default.speed) == ("joint_velocity", 1.0)
    assert default.to_dict() == {
        "horizon": 15,
        "action_dim": 32,
        "executed_dims": 8,
        "fps": 15.0,
    }  # (files and metadata unchanged)
    droid = ActionLayout(action_space="droid", speed=1 / 3)
    assert droid.to_dict()["action_space"] == "droid" and ActionLayout(**droid.to_dict()) == droid
    with pytest.raises(ConfigError, match="unknown action space"):
        ActionLayout(action_space="cartesian")
    with pytest.raises(ConfigError, match="speed factor"):
        ActionLayout(speed=2.0)
    with pytest.raises(ConfigError, match="executed_dims must be 8"):
        ActionLayout(action_dim=32, executed_dims=9, action_space="droid")
