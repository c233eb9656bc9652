"""``--robot SPEC`` parsing and the built-in backends' argument checks."""

import pytest

from assistron.errors import ConfigError
from assistron.robots.franka import FrankaOptions
from assistron.robots.registry import RobotContext, make_robot, parse_robot
from assistron.sim.robot import SimRobot
from robots.helpers import HOST


def test_specs_parse_into_backend_host_and_options():
    assert str(parse_robot(None)) == "sim" and parse_robot("").backend == "sim"
    t = parse_robot("franka:172.16.0.2?arm=panda&dynamics=0.1")
    assert (t.backend, t.target) == ("franka", "172.16.0.2")
    assert dict(t.options) == {"arm": "panda", "dynamics": "0.1"}
    assert str(t) == "franka:172.16.0.2?arm=panda&dynamics=0.1"


@pytest.mark.parametrize(
    "bad, fix",
    [
        ("ur5:10.0.0.1", "use one of sim, franka"),
        ("franka:", "names no host"),
        ("franka:h?dynamics", "key=value"),
    ],
)
def test_bad_specs_name_the_fix(bad, fix):
    with pytest.raises(ConfigError, match=fix):
        parse_robot(bad)


def test_franka_options_are_validated():
    o = FrankaOptions.parse(
        {"arm": "fr3", "dynamics": "0.2", "gripper": "off", "homing": "off", "state_age": "0.2"}
    )
    assert (o.arm, o.dynamics, o.gripper, o.homing, o.state_age) == ("fr3", 0.2, False, False, 0.2)
    assert FrankaOptions.parse({"execution": "position"}).execution == "position"
    for options, fix in [
        ({"speed": "1"}, "unknown franka option 'speed'"),
        ({"dynamics": "2"}, "in \\(0, 1\\]"),
        ({"arm": "ur5"}, "unknown robot spec 'ur5'; use one of"),
        ({"realtime": "yes"}, "not a valid value \\(ignore\\|enforce\\)"),
        ({"torque": "nan"}, "must be > 0"),
        ({"state_age": "0"}, "must be > 0"),
        ({"execution": "torque"}, "auto\\|velocity\\|position"),
        ({"homing": "maybe"}, "not a valid value"),
    ]:
        with pytest.raises(ConfigError, match=fix):
            FrankaOptions.parse(options)


def test_the_simulated_table_is_the_default_robot():
    robot = make_robot("sim", RobotContext(render=False, time_limit_s=3.0))
    try:
        assert isinstance(robot, SimRobot) and not robot.realtime and robot.spec.name == "sim"
        step = robot.reset(seed=0)
        assert step.observation["joint_position"].shape == (7,) and not step.faults
    finally:
        robot.close()
    with pytest.raises(ConfigError, match="--camera is for a real arm"):
        make_robot("sim", RobotContext(cameras=("wrist=opencv:0",)))


def test_a_franka_run_that_needs_images_asks_for_its_cameras():
    with pytest.raises(ConfigError, match="--camera exterior=opencv"):
        make_robot(f"franka:{HOST}", RobotContext(render=True))
    with pytest.raises(ConfigError, match="needs the arm's address"):
        make_robot("franka", RobotContext(render=False))


def test_a_panda_is_refused_by_an_fr3_only_libfranka_naming_the_fix():
    """franky-control 2.x bundles libfranka 0.21: FR3 robot servers only (franky-sim is one)."""
    with pytest.raises(ConfigError, match=r"FR3 robot servers only.*server version"):
        FrankaOptions.parse({"arm": "panda"})
    with pytest.raises(ConfigError, match="FR3 robot servers only"):
        make_robot(f"franka:{HOST}?arm=panda", RobotContext(render=False))
