"""The arms' numbers, written once, and what reads them (safety, IK, the simulated table)."""

import mujoco
import numpy as np
import pytest

from assistron.control.safety import SafetyConfig
from assistron.core.interfaces import RobotSpec
from assistron.core.robot_specs import FR3, PANDA, get_robot_spec
from assistron.errors import ConfigError
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.sim.robot import SIM_PANDA
from assistron.teleop.ik import IKConfig


def test_the_fr3_model_puts_the_tcp_where_franka_desk_does():
    """Franka's 'ready' pose has the Franka Hand's TCP at (0.307, 0, 0.487) m, pointing down."""
    kin = FR3.kinematics()
    data = mujoco.MjData(kin.model)
    data.qpos[:7] = FR3.home
    mujoco.mj_kinematics(kin.model, data)
    site = kin.model.site(kin.tcp_site).id
    np.testing.assert_allclose(data.site_xpos[site], [0.3069, 0.0, 0.4869], atol=1e-3)
    np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-6)
    assert kin.model.ngeom < 20  # meshes dropped: kinematics only


def test_each_arm_s_model_carries_its_joint_ranges():
    for spec in (FR3, PANDA):
        kin = spec.kinematics()
        ids = [kin.model.joint(j).id for j in kin.joints]
        np.testing.assert_array_equal(kin.model.jnt_range[ids, 0], spec.position_lower)
        np.testing.assert_array_equal(kin.model.jnt_range[ids, 1], spec.position_upper)


def test_the_simulated_arm_is_the_panda_with_its_model_s_ranges_and_the_cell_s_box():
    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    try:
        np.testing.assert_array_equal(env.q_low, SIM_PANDA.position_lower)
        np.testing.assert_array_equal(env.q_high, SIM_PANDA.position_upper)
    finally:
        env.close()
    assert SIM_PANDA.velocity_limits == PANDA.velocity_limits
    assert SIM_PANDA.acceleration_limits == PANDA.acceleration_limits
    assert (SIM_PANDA.workspace_lower, SIM_PANDA.workspace_upper) == (
        S.WORKSPACE_LOWER,
        S.WORKSPACE_UPPER,
    )


def test_the_velocity_limits_have_one_home():
    """The safety filter, the teleop IK and the scene's actuators read the Panda's limits."""
    assert SafetyConfig().velocity_limits == PANDA.velocity_limits
    assert tuple(IKConfig().velocity_limits) == PANDA.velocity_limits
    np.testing.assert_array_equal(S.JOINT_VELOCITY_LIMITS, PANDA.velocity_limits)


def test_fr3_limits_are_the_stricter_of_franka_s_and_franky_s():
    franky_acc = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)  # franky 2.0's joint limits
    assert FR3.acceleration_limits == tuple(min(10.0, a) for a in franky_acc)
    assert FR3.velocity_limits == PANDA.velocity_limits  # below the FR3's 2.62 / 5.26 / 4.18


def test_safety_for_a_robot_takes_its_limits_box_and_period():
    cfg = SafetyConfig.for_robot(FR3, velocity_scale=0.3)
    assert cfg.position_lower == FR3.position_lower and cfg.workspace_upper == FR3.workspace_upper
    assert cfg.acceleration_limits == FR3.acceleration_limits and cfg.velocity_scale == 0.3
    assert cfg.dt == pytest.approx(1 / 15)


def test_a_spec_with_bad_numbers_names_the_problem():
    base = dict(PANDA.__dict__)
    with pytest.raises(ValueError, match="must have 7 entries"):
        RobotSpec(**{**base, "velocity_limits": (1.0,) * 6})
    with pytest.raises(ValueError, match="position_upper must exceed"):
        RobotSpec(**{**base, "position_upper": PANDA.position_lower})
    with pytest.raises(ValueError, match="workspace box is empty"):
        RobotSpec(**{**base, "workspace_upper": (0.0, 0.0, 0.0)})
    with pytest.raises(ConfigError, match="unknown robot spec 'ur5'; use one of"):
        get_robot_spec("ur5")


def test_package_dir_finds_a_packages_folder_or_names_the_fix():
    from assistron.core.robot_specs import package_dir
    from assistron.errors import MissingFileError

    here = package_dir("assistron", "sim", "scene.py", "unused")
    assert (here / "scene.py").is_file() and here.name == "sim"
    with pytest.raises(MissingFileError, match=r"marker\.xml not found in .*: pip install it"):
        package_dir("assistron", "sim", "marker.xml", "pip install it")
    with pytest.raises(MissingFileError, match=r"chain\.xml not found in /nonexistent/assets: fix"):
        package_dir("no_such_package_here", "assets", "chain.xml", "fix")


def test_adding_a_robot_spec_is_one_registration(capsys):
    """A new arm: one ``register_robot_spec`` call; its name then reaches ``?arm=``, the safety
    filter's limits, ``assistron robot info`` and its help."""
    from dataclasses import replace

    from assistron.app.cli import main
    from assistron.control.safety import SafetyConfig
    from assistron.core.robot_specs import ROBOT_SPECS, register_robot_spec
    from assistron.robots.franka_options import FrankaOptions

    slow = replace(
        PANDA,
        name="slow_panda",
        velocity_limits=tuple(0.5 * v for v in PANDA.velocity_limits),
        description="a Panda at half speed",
    )
    register_robot_spec(slow)
    try:
        assert FrankaOptions.parse({"arm": "slow_panda"}).arm == "slow_panda"
        half = np.asarray(SafetyConfig.for_robot(PANDA).velocity_limits) * 0.5
        np.testing.assert_allclose(SafetyConfig.for_robot(slow).velocity_limits, half)
        assert main(["robot", "info", "slow_panda"]) == 0
        assert '"name": "slow_panda"' in capsys.readouterr().out
        assert "slow_panda (a Panda at half speed)" in ROBOT_SPECS.help_text()
    finally:
        ROBOT_SPECS.remove("slow_panda")
