"""The Franka backend through franky-control, against franky-sim on loopback: the real client
library speaking libfranka's real protocol to a MuJoCo FR3 (no mock anywhere)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from assistron.core.robot_specs import FR3
from assistron.errors import RobotConnectionError, RobotError
from assistron.robots.franka import FrankaOptions, FrankaRobot
from robots.helpers import HOST

DT = 1 / 15


def _drive(robot: FrankaRobot, command: np.ndarray, ticks: int) -> list:
    steps = []
    for _ in range(ticks):
        start = time.perf_counter()
        steps.append(robot.act(command, 2 * DT))
        time.sleep(max(0.0, DT - (time.perf_counter() - start)))
    return steps


def _still_after(robot: FrankaRobot, limit_s: float) -> float:
    """Seconds of the controller's clock from now until the arm is still (every joint under
    0.01 rad/s, from positions 20 ms apart); inf if not within ``limit_s``. The controller's
    clock, not the wall clock: a simulator on a loaded machine runs slower than real time."""
    state = robot._robot.state
    start = prev_t = state.time.to_sec()
    prev_q = np.asarray(state.q)
    while prev_t - start < limit_s:
        time.sleep(0.02)
        state = robot._robot.state
        t, q = state.time.to_sec(), np.asarray(state.q)
        if t - prev_t > 0.01:
            if np.max(np.abs(q - prev_q)) / (t - prev_t) < 0.01:
                return t - start
            prev_t, prev_q = t, q
    return float("inf")


def test_the_arm_follows_joint_velocity_commands_and_brakes_when_they_stop(franky_sim):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False))
    try:
        first = robot.reset().observation
        q0 = first["joint_position"].astype(float)
        np.testing.assert_allclose(q0, FR3.home, atol=1e-3)
        command = np.array([0.2, 0.0, 0.0, -0.15, 0.0, 0.0, 0.1, 0.0])
        steps = _drive(robot, command, 30)  # 2 s at 15 Hz
        last = steps[-1].observation
        moved = last["joint_position"] - q0
        # the command integrated over the controller's own clock (a simulator on a loaded
        # machine runs slower than the wall clock); franky ramps within the dynamics limits,
        # and a tick that comes late on a loaded machine lets the motion end (the robot-side
        # watchdog): the arm moves the commanded way, by up to the commanded amount, never more
        expected = command[:7] * (last["robot_time"] - first["robot_time"])
        driven = command[:7] != 0
        cosine = moved @ expected / (np.linalg.norm(moved) * np.linalg.norm(expected))
        assert cosine > 0.99, (moved, expected)
        assert np.all(
            (moved[driven] / expected[driven] > 0.7) & (moved[driven] / expected[driven] < 1.05)
        ), (moved, expected)
        assert np.abs(moved[~driven]).max() < 0.01
        # the speed reached, over the last 10 ticks of the controller's clock (the measured
        # joint velocity of the light wrist joint rings by +-0.06 rad/s in the simulator)
        a, b = steps[-11].observation, last
        speed = (b["joint_position"] - a["joint_position"]) / (b["robot_time"] - a["robot_time"])
        np.testing.assert_allclose(speed, command[:7], atol=0.02)
        assert _still_after(robot, 1.0) < 0.5  # hold time (2 periods) + braking
    finally:
        robot.close()


def test_a_reflex_is_a_robot_error_and_recovery_resumes_motion(franky_sim):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False))
    try:
        robot.reset()
        command = np.array([0.15, 0, 0, 0, 0, 0, 0, 0.0])
        _drive(robot, command, 5)
        franky_sim.inject_reflex()
        with pytest.raises(RobotError, match="reflex"):
            _drive(robot, command, 15)
        robot.recover()
        steps = _drive(robot, command, 10)
        assert steps[-1].observation["joint_velocity"][0] > 0.1  # moving again
    finally:
        robot.close()


def test_the_gripper_closes_and_opens_without_blocking_a_tick(franky_sim):
    robot = FrankaRobot(HOST, FrankaOptions())  # the hand is homed at connect
    try:
        robot.reset()
        hand = robot._hand
        assert hand.open_width == hand.gripper.max_width > 0.07  # the width the hand reports
        close = np.array([0.0] * 7 + [1.0])
        start = time.perf_counter()
        steps = _drive(robot, close, 20)
        assert max(s.observation["gripper_position"][0] for s in steps[-3:]) > 0.9
        assert time.perf_counter() - start < 20 * DT + 0.5  # never blocked by the hand
        steps = _drive(robot, np.zeros(8), 25)
        assert steps[-1].observation["gripper_position"][0] < 0.1  # open (width 0.08)
    finally:
        robot.close()


def test_a_gripper_command_sent_while_the_last_runs_never_blocks_the_tick(franky_sim):
    """Close, open and close again on three ticks in a row: franky's own async calls would join
    the running command first (about a second each); the hand's thread takes the newest."""
    robot = FrankaRobot(HOST, FrankaOptions())
    try:
        robot.reset()
        closed, still = np.array([0.0] * 7 + [1.0]), np.zeros(8)
        calls = []
        for command in (closed, still, closed):
            start = time.perf_counter()
            robot.act(command, 2 * DT)
            calls.append(time.perf_counter() - start)
        assert max(calls) < 0.1, calls
        steps = _drive(robot, closed, 30)
        assert steps[-1].observation["gripper_position"][0] > 0.9  # the newest wish: closed
        assert not steps[-1].faults
    finally:
        robot.close()


def test_a_simulator_killed_mid_motion_is_a_lost_connection(franky_sim):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False))
    try:
        robot.reset()
        _drive(robot, np.array([0.1] + [0.0] * 7), 5)
        franky_sim.kill()
        with pytest.raises(RobotConnectionError, match="lost the connection"):
            _drive(robot, np.array([0.1] + [0.0] * 7), 45)  # libfranka notices within 1 s
    finally:
        robot.close()


def test_no_arm_at_the_address_names_the_fixes():
    with pytest.raises(RobotConnectionError, match="FCI is activated"):
        FrankaRobot("127.0.0.9", FrankaOptions(gripper=False))
