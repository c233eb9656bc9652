"""What stops the arm when something fails, on franky-sim, timed from the fault itself: the
simulator records its own arm (``FrankySim(trace=...)``: wall clock, its clock, joints every
5 ms), so no second client is needed to see the arm after a fault. Each failure of the table in
``docs/robots.md`` (planner stall, process frozen, process killed, cable pulled, franky-sim
killed) with both executions (a joint velocity per tick; DROID's joint position target), on
franky-sim as published and with the FR3's communication reflex emulated (20 ms without a
command aborts the motion, as a physical FR3 does).

The client of the process tests is a real process driving joint 1 through ``FrankaRobot`` at
15 Hz (``assistron.testing.franka.DRIVER``); the others drive in this process. Times are
asserted with the slack a loaded 2-core machine needs; the measured values are in
``docs/robots.md``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from assistron.errors import RobotConnectionError
from assistron.robots.franka import FrankaOptions, FrankaRobot
from assistron.robots.franky_sim import FR3_MISSED_COMMANDS, FrankySim, speed_between, still_after
from assistron.testing.franka import DRIVER
from robots.helpers import HOST

DT = 1 / 15
SPEED = 0.2  # rad/s on joint 1
EXECUTIONS = ("velocity", "position")


def _driver(execution: str, tmp_path) -> subprocess.Popen:
    err = (tmp_path / f"driver-{execution}.txt").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, execution, str(SPEED), HOST],
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
    )
    line = proc.stdout.readline()  # type: ignore[union-attr]
    assert line.startswith("DRIVING"), (tmp_path / f"driver-{execution}.txt").read_text()
    time.sleep(0.5)
    return proc


def _moving(sim: FrankySim, before: float) -> float:
    """The arm's speed over the 0.4 s before ``before`` (it was being driven)."""
    return speed_between(sim.trace(), before - 0.4, before)


def _end(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGCONT)
    proc.kill()
    proc.wait(timeout=10)


@pytest.mark.parametrize("execution", EXECUTIONS)
def test_a_stalled_planner_stops_the_arm_on_its_own(traced, execution):
    """The process lives, commands stop: the velocity motion ends after its two periods and
    franky brakes; the position target is reached and held."""
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False), execution=execution)
    try:
        robot.reset()
        for _ in range(20):
            start = time.perf_counter()
            robot.act(np.array([SPEED] + [0.0] * 7), 2 * DT)
            time.sleep(max(0.0, DT - (time.perf_counter() - start)))
        stalled = time.monotonic()
        assert _moving(traced, stalled) > 0.03
        time.sleep(1.0)
        wall, arm = still_after(traced.trace(), stalled)
        assert arm < 0.5, (wall, arm)  # hold time (2 periods) + braking, on the arm's clock
    finally:
        robot.close()


@pytest.mark.parametrize("execution", EXECUTIONS)
def test_a_killed_process_leaves_franky_sim_still_when_its_connection_closes(
    traced, execution, tmp_path
):
    proc = _driver(execution, tmp_path)
    killed = time.monotonic()
    assert _moving(traced, killed) > 0.03
    proc.kill()
    proc.wait(timeout=10)
    time.sleep(1.0)
    wall, _ = still_after(traced.trace(), killed)
    assert wall < 0.5  # franky-sim freezes the arm when the TCP connection closes


def test_a_frozen_process_leaves_franky_sim_moving_in_velocity_execution(traced, tmp_path):
    """franky-sim has no communication reflex: a SIGSTOPped client's last 1 ms velocity
    command stays in force, and the arm keeps moving until the process resumes."""
    proc = _driver("velocity", tmp_path)
    try:
        frozen = time.monotonic()
        before = _moving(traced, frozen)
        proc.send_signal(signal.SIGSTOP)
        time.sleep(1.2)
        during = speed_between(traced.trace(), frozen + 0.3, frozen + 1.2)
        assert before > 0.15 and during > 0.8 * before, (before, during)
    finally:
        _end(proc)


def test_a_frozen_process_leaves_a_position_target_held(traced, tmp_path):
    proc = _driver("position", tmp_path)
    try:
        frozen = time.monotonic()
        assert _moving(traced, frozen) > 0.03
        proc.send_signal(signal.SIGSTOP)
        time.sleep(1.0)
        wall, arm = still_after(traced.trace(), frozen)
        assert arm < 0.5, (wall, arm)  # the last target is at most one step ahead
    finally:
        proc.kill()  # never resumed: see docs/robots.md (a position motion resumed runs away)
        proc.wait(timeout=10)


@pytest.mark.parametrize("traced", [FR3_MISSED_COMMANDS], indirect=True)
@pytest.mark.parametrize("execution", EXECUTIONS)
def test_the_fr3_communication_reflex_stops_a_frozen_process_and_says_so(
    traced, execution, tmp_path
):
    """As a physical FR3: no command for 20 ms aborts the motion; the resumed client gets the
    reflex (``communication_constraints_violation``), which the loop latches as an error."""
    proc = _driver(execution, tmp_path)
    frozen = time.monotonic()
    assert _moving(traced, frozen) > 0.03
    proc.send_signal(signal.SIGSTOP)
    time.sleep(1.0)
    wall, arm = still_after(traced.trace(), frozen)
    assert arm < 0.5, (wall, arm)  # the reflex after 20 ms; the arm settles on its last target
    proc.send_signal(signal.SIGCONT)
    assert proc.wait(timeout=20) != 0
    err = (tmp_path / f"driver-{execution}.txt").read_text()
    assert "communication_constraints_violation" in err and "RobotError" in err
    time.sleep(0.5)
    t = time.monotonic()
    assert speed_between(traced.trace(), t - 0.5, t) < 0.01  # still after the resume too


def _drive_until_fault(robot: FrankaRobot, fault_at: int, inject, ticks: int = 60):
    """Drive, call ``inject`` after ``fault_at`` ticks. Returns the ticks (counted from the
    first one whose state had a clock that had not moved on since the tick before, the first
    the client could see) of each step with a fault, the first fault's message, and the
    connection error if the link went."""
    faulted, message, clocks = [], None, []
    for k in range(ticks):
        start = time.perf_counter()
        if k == fault_at:
            inject()
        try:
            step = robot.act(np.array([SPEED] + [0.0] * 7), 2 * DT)
        except RobotConnectionError as exc:
            return _since_stuck(faulted, clocks), message, exc
        clocks.append(step.observation["robot_time"])
        if step.faults:
            faulted.append(k)
            message = message or step.faults[0]
        time.sleep(max(0.0, DT - (time.perf_counter() - start)))
    return _since_stuck(faulted, clocks), message, None


def _since_stuck(faulted: list[int], clocks: list[float]) -> list[int]:
    stuck = next(k for k in range(1, len(clocks)) if clocks[k] == clocks[k - 1])
    return [k - stuck for k in faulted]


@pytest.mark.parametrize("execution", EXECUTIONS)
def test_a_pulled_cable_is_a_frozen_arm_clock_within_two_ticks(traced, execution):
    """franky-sim drops every packet both ways: the client's state stops (franky returns its
    last one): the fault is reported within 2 ticks and libfranka gives up after about 1 s.
    franky-sim itself keeps the last command: a velocity keeps the arm moving."""
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False), execution=execution)
    try:
        robot.reset()
        cut = []
        faulted, message, lost = _drive_until_fault(
            robot, 20, lambda: (traced.cut_cable(), cut.append(time.monotonic()))
        )
        assert faulted and faulted[0] <= 2, faulted  # within 2 ticks of a stopped clock
        assert "arm state frozen" in message
        assert lost is not None and "lost the connection" in str(lost)
        time.sleep(0.3)
        after = speed_between(traced.trace(), cut[0] + 0.3, time.monotonic())
        assert (after > 0.15) if execution == "velocity" else (after < 0.01), after
    finally:
        robot.close()


@pytest.mark.parametrize("traced", [FR3_MISSED_COMMANDS], indirect=True)
def test_a_pulled_cable_trips_the_emulated_fr3_reflex(traced):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False), execution="velocity")
    try:
        robot.reset()
        cut = []
        _drive_until_fault(robot, 20, lambda: (traced.cut_cable(), cut.append(time.monotonic())))
        wall, arm = still_after(traced.trace(), cut[0])
        assert arm < 0.3, (wall, arm)
    finally:
        robot.close()


def test_franky_sim_killed_is_a_frozen_clock_within_two_ticks_then_a_lost_connection(traced):
    robot = FrankaRobot(HOST, FrankaOptions(gripper=False))
    try:
        robot.reset()
        faulted, message, lost = _drive_until_fault(robot, 20, traced.kill)
        assert faulted and faulted[0] <= 2, faulted  # within 2 ticks of a stopped clock
        assert "the controller's clock has stood at" in message
        assert lost is not None
    finally:
        robot.close()
