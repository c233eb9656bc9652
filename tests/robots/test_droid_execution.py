"""DROID's actions executed as DROID executes them, on franky-sim: the recorded DROID-scale chunk
(``benchmarks/data/droid_chunk.json``, from ``benchmarks/droid_chunk.py``) goes through DROID's
rule, the safety filter of the FR3 under the shipped dynamics factor, and ``FrankaRobot`` in
both executions; the measured path follows the path the safety filter let through. The start
pose, the execution chosen by the policy's action space, and the re-plan schedule it declares.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistron.assembly.system import policy_schedule, speed_note
from assistron.control.loop import LoopConfig
from assistron.core.action_space import DROID_START_POSE, get_action_space
from assistron.core.interfaces import ActionLayout
from assistron.errors import ConfigError, UserError
from assistron.robots.franka import FrankaOptions, FrankaRobot
from assistron.robots.home import confirm_and_home, policy_start_pose
from assistron.robots.registry import RobotContext, make_robot
from assistron.testing.franka import execute_chunk, path_comparison, read_droid_chunk
from robots.helpers import HOST

CHUNK = Path(__file__).resolve().parents[2] / "benchmarks" / "data" / "droid_chunk.json"

AUTHORS_SPEED = 1 / 3


@pytest.mark.parametrize("execution", ["velocity", "position"])
def test_a_recorded_droid_chunk_moves_the_arm_along_its_safe_path(franky_sim, execution):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False), execution=execution)
    try:
        run = execute_chunk(robot, read_droid_chunk(CHUNK), AUTHORS_SPEED)
    finally:
        robot.close()
    paths = path_comparison(run)
    # every joint that the chunk moves travels 0.7-1.3 of the path the safety filter let through
    # (franky ramps within the dynamics limits), the measured path stays near it, and the arm
    # stops once the commands stop. A velocity lasts until the next tick on the arm's clock (a
    # simulator on a loaded machine runs behind the wall clock); a target is one step ahead.
    clock = "_on_arm_clock" if execution == "velocity" else ""
    ratios = np.array(paths[f"executed_over_safety{clock}"])
    assert ratios.size >= 2 and np.all((ratios > 0.7) & (ratios < 1.3)), paths
    gap = paths["max_gap_to_safety_on_arm_clock_rad" if clock else "max_gap_to_safety_rad"]
    assert gap < 0.1, paths
    stop = np.abs(np.subtract(paths["after_stop_travel_rad"], paths["executed_travel_rad"]))
    assert stop.max() < 0.05, paths


def test_the_policy_s_action_space_picks_the_execution_and_the_schedule(franky_sim):
    droid = ActionLayout(action_space="droid", speed=AUTHORS_SPEED)
    assert get_action_space("droid").execution == "position"
    assert get_action_space("joint_velocity").execution == "velocity"
    for execution, expected in ((None, "velocity"), ("position", "position")):
        assert _execution_of(execution) == expected
    # openpi's DROID client runs 8 steps open loop: sync and async alike, unless set by hand
    loop = policy_schedule(LoopConfig(), droid)
    assert (loop.open_loop_steps, loop.schedule.min_execution_steps) == (8, 8)
    mine = LoopConfig(open_loop_steps=4)
    assert policy_schedule(mine, droid).open_loop_steps == 4
    assert policy_schedule(LoopConfig(), ActionLayout()).schedule.min_execution_steps == 5


def _execution_of(execution: str | None) -> str:
    """The execution a franka robot built for a policy that declares ``execution`` uses (the
    robot is gone when this returns: libfranka serves one client at a time)."""
    robot = make_robot(f"franka:{HOST}?gripper=off", RobotContext(False, execution=execution))
    try:
        return robot.execution.name
    finally:
        robot.close()


def test_the_start_up_note_says_how_far_the_safety_caps_slow_a_droid_chunk():
    from assistron.control.safety import SafetyConfig
    from assistron.core.robot_specs import FR3
    from assistron.robots.franka import dynamics_spec

    safety = SafetyConfig.for_robot(dynamics_spec(FR3, 0.2))
    note = speed_note(
        ActionLayout(action_space="droid", speed=AUTHORS_SPEED),
        LoopConfig(safety=safety),
        "franka",
    )
    # 0.5 x 0.2 x the FR3's 2.175 / 2.61 rad/s; at 1 rad/s per DROID unit (speed 1/3)
    assert "0.217-0.261 rad/s" in note and "0.217-0.261 (per joint)" in note
    assert speed_note(ActionLayout(), LoopConfig(safety=safety), "franka") is None
    chunk = np.abs(read_droid_chunk(CHUNK)[:, :7]).max()
    assert chunk > 0.261  # the recorded chunk's peaks are slowed at this speed (robot.json)


def test_homing_goes_to_droid_s_start_pose_after_a_yes(franky_sim):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False), execution="position")
    try:
        q0 = robot.reset().observation["joint_position"].astype(float)
        asked = []
        with pytest.raises(UserError, match="did not move"):
            confirm_and_home(robot, "droid", ask=lambda q: asked.append(q) or "n")
        assert "DROID's start pose" in asked[0] and "[y/N]" in asked[0]
        np.testing.assert_allclose(robot.reset().observation["joint_position"], q0, atol=2e-3)
        reached = confirm_and_home(robot, "droid", ask=lambda q: "y")
        np.testing.assert_allclose(reached, DROID_START_POSE, atol=5e-3)
        assert policy_start_pose("droid") == "droid" and policy_start_pose(None) == "home"
        with pytest.raises(ConfigError, match="comma-separated"):
            confirm_and_home(robot, "1,2,3", yes=True)
        with pytest.raises(ConfigError, match="within the fr3's ranges"):
            robot.home([0, 0, 0, 0, 0, 0, 0])  # joint 4 and 6 outside the FR3's ranges
    finally:
        robot.close()


def test_robot_home_asks_first_and_moves_with_yes(franky_sim):
    import subprocess

    from robots.helpers import ASSISTRON

    cmd = [ASSISTRON, "robot", "home", f"franka:{HOST}?gripper=off"]
    refused = subprocess.run(cmd, input="", capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "not homed: the arm did not move" in refused.stderr
    assert "Traceback" not in refused.stderr
    done = subprocess.run([*cmd, "--yes"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "fr3: at droid" in done.stdout
    bad = subprocess.run([*cmd, "--pose", "up"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--pose 'up'" in bad.stderr and "Traceback" not in bad.stderr


def test_robot_check_reads_the_arm_and_the_hand(franky_sim):
    """``robot check`` connects and reads the joints and the gripper (it asks the franka backend
    for ``homing=off``: homing would move the fingers)."""
    import subprocess

    from robots.helpers import ASSISTRON

    done = subprocess.run(
        [ASSISTRON, "robot", "check", f"franka:{HOST}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith("fr3: joints [") and "rad, gripper 0." in done.stdout
