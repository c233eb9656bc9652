"""The Franka backend on franky-sim: what a tick's robot I/O costs, how steady a 15 Hz loop is
alone and beside a busy process, how soon a command moves the arm, how soon it is still after
the last command, what stops the arm after each failure (timed from the fault on franky-sim's
own record of its arm), and a recorded DROID-scale chunk's commanded vs executed joint paths in
both executions.

franky-sim (a MuJoCo FR3 speaking libfranka's protocol) runs in its own process, driven by the
real franky-control; every number here is from that pair on this machine (named in the JSON),
not from a physical arm: the simulator's 1 kHz loop shares the CPUs with the control loop, and
on a loaded machine it runs slower than the wall clock (its own clock is reported beside).

    nice -n 0 .venv/bin/python benchmarks/robot.py [--seconds 20] [--only failures droid_paths]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from assistron.testing.franka import DRIVER, execute_chunk, path_comparison, read_droid_chunk
from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "robot.json"
DT = 1 / 15


def _pct(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs, dtype=float)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


def _videos(tmp: Path) -> dict[str, Path]:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from faults import _videos as record

    return record(tmp)


def io_cost(cameras: list[str] | None, ticks: int) -> dict[str, Any]:
    """``FrankaRobot.act`` (the motion command, the state read, the gripper, the cameras' newest
    frames) timed over ``ticks`` ticks at 15 Hz."""
    from assistron.robots.cameras import CameraSet, parse_camera
    from assistron.robots.franka import FrankaOptions, FrankaRobot

    cams = CameraSet([parse_camera(c) for c in cameras]) if cameras else None
    robot = FrankaRobot("127.0.0.1", FrankaOptions(), cams)
    cost: list[float] = []
    try:
        robot.reset()
        command = np.array([0.05, 0, 0, 0, 0, 0, 0, 0.0])
        for k in range(ticks):
            start = time.perf_counter()
            robot.act(command * (1 if (k // 30) % 2 == 0 else -1), 2 * DT)
            cost.append(1e3 * (time.perf_counter() - start))
            time.sleep(max(0.0, DT - (time.perf_counter() - start)))
    finally:
        robot.close()
    return {"act_ms": _pct(cost[5:])}


def jitter(videos: dict[str, Path], seconds: float, busy: bool) -> dict[str, Any]:
    """The whole system (Assistron, the shipped models, file cameras, a scripted pad that
    drives) paced by RealtimeRunner for ``seconds``: tick start intervals against 66.7 ms."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from assistron.assembly.realtime import RealtimeRunner
    from faults import idle, make_franka_system, push, warm_up

    load = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
    cams = [f"exterior=file:{videos['exterior']}", f"wrist=file:{videos['wrist']}"]
    system = make_franka_system((idle(30) + push(60) + idle(30) + push(60, -0.8)) * 20, cams)
    try:
        warm_up(system.loop)
        runner = RealtimeRunner(system.loop)
        starts: list[float] = []
        clock: list[float] = []
        ticks = round(seconds * 15)
        while len(starts) < ticks and not system.loop.done:
            starts.append(time.perf_counter())
            runner.tick()
            clock.append(float(system.loop.obs["robot_time"]))
        intervals = 1e3 * np.diff(starts)
        stats = runner.stats.summary()
        return {
            "tick_interval_ms": _pct(intervals.tolist()),
            "jitter_ms": _pct(np.abs(intervals - 1e3 * DT).tolist()),
            "tick_compute_ms": {"p50": stats["tick_ms_p50"], "p99": stats["tick_ms_p99"]},
            "missed_deadlines": stats["missed_deadlines"],
            "miss_rate": stats["miss_rate"],
            "skipped_periods": stats["skipped_periods"],
            "arm_clock_per_wall_second": float((clock[-1] - clock[0]) / (starts[-1] - starts[0])),
            "busy_process": busy,
        }
    finally:
        system.close()
        if load is not None:
            load.kill()


def _speed(robot: Any) -> tuple[float, float, np.ndarray]:
    s = robot._robot.state
    return time.perf_counter(), s.time.to_sec(), np.asarray(s.q)


def latency_and_stop(repeats: int) -> dict[str, Any]:
    """From rest, 0.2 rad/s on joint 1 (asynchronous, every tick): until the arm moves at half
    of it; after 2 s, no more commands: until it is still (< 0.01 rad/s), on both clocks."""
    from assistron.robots.franka import FrankaOptions, FrankaRobot

    robot = FrankaRobot("127.0.0.1", FrankaOptions(gripper=False))
    move, stop, move_arm, stop_arm = [], [], [], []
    try:
        robot.reset()
        for k in range(repeats):
            command = np.array([0.2 if k % 2 == 0 else -0.2] + [0.0] * 7)
            w0, a0, q = _speed(robot)
            robot.act(command, 2 * DT)
            moved, last, prev = None, time.perf_counter(), (a0, q)
            while time.perf_counter() - w0 < 2.0:
                if time.perf_counter() - last >= DT:
                    robot.act(command, 2 * DT)
                    last = time.perf_counter()
                time.sleep(0.002)
                w, a, q = _speed(robot)
                if a - prev[0] >= 0.01:
                    v = abs(q[0] - prev[1][0]) / (a - prev[0])
                    if moved is None and v > 0.1:
                        moved = (w - w0, a - a0)
                    prev = (a, q)
            move.append(moved[0] if moved else float("inf"))
            move_arm.append(moved[1] if moved else float("inf"))
            w0, a0, q = _speed(robot)  # the last command was sent <= 1 period ago
            w0, a0 = last, a0 - (w0 - last)
            prev, still = (a0, q), None
            while time.perf_counter() - w0 < 3.0 and still is None:
                time.sleep(0.005)
                w, a, q = _speed(robot)
                if a - prev[0] >= 0.02:
                    if np.abs(q - prev[1]).max() / (a - prev[0]) < 0.01:
                        still = (w - w0, a - a0)
                    prev = (a, q)
            stop.append(still[0] if still else float("inf"))
            stop_arm.append(still[1] if still else float("inf"))
    finally:
        robot.close()
    return {
        "command_to_motion_s": {"wall": _pct(move), "arm_clock": _pct(move_arm)},
        "last_command_to_still_s": {"wall": _pct(stop), "arm_clock": _pct(stop_arm)},
        "definitions": "motion: joint 1 at > 0.1 rad/s (half the command) from positions 10 ms "
        "apart; still: every joint below 0.01 rad/s from positions 20 ms apart; one motion lasts "
        "2 periods (133 ms), then franky brakes within the dynamics limits (factor 0.2)",
    }


FAILURES = ("stall", "frozen", "killed", "cable", "sim_killed")
"""The failures of ``docs/robots.md``'s table: the planner / loop stalls (the process lives),
the process is frozen (SIGSTOP), killed (SIGKILL), the cable is pulled, franky-sim is killed."""


def _drive(execution: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, execution, "0.2", "127.0.0.1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().startswith("DRIVING")
    time.sleep(0.5)
    return proc


def _in_process(execution: str, inject: Any, stop_at: int | None = None) -> dict[str, Any]:
    """Drive joint 1 in this process and ``inject`` the fault after 20 ticks (``stop_at``:
    stop commanding there, the process alive); the ticks until the client reports a frozen arm
    clock (from the first tick on a stopped clock) and until the link is lost."""
    from assistron.errors import RobotConnectionError
    from assistron.robots.franka import FrankaOptions, FrankaRobot

    robot = FrankaRobot("127.0.0.1", FrankaOptions(gripper=False), execution=execution)
    clocks, fault, lost, t0 = [], None, None, None
    try:
        robot.reset()
        for k in range(60 if stop_at is None else stop_at):
            start = time.perf_counter()
            if k == 20:
                t0 = time.monotonic()
                inject()
            try:
                step = robot.act(np.array([0.2] + [0.0] * 7), 2 * DT)
            except RobotConnectionError:
                lost = k
                break
            clocks.append(step.observation["robot_time"])
            fault = k if fault is None and step.faults else fault
            time.sleep(max(0.0, DT - (time.perf_counter() - start)))
        t0 = time.monotonic() if stop_at is not None else t0
        time.sleep(1.5 if stop_at is not None else 0.0)
    finally:
        robot.close()
    stuck = next((k for k in range(1, len(clocks)) if clocks[k] == clocks[k - 1]), None)
    return {
        "t0": t0,
        "client_reports_frozen_clock_after_ticks": None
        if fault is None or stuck is None
        else fault - stuck,
        "client_loses_the_link_after_ticks": None if lost is None else lost - 20,
    }


def _process(kind: str, execution: str, reflex: int | None) -> dict[str, Any]:
    """The client in a process of its own, frozen (SIGSTOP) or killed (SIGKILL)."""
    import signal

    proc = _drive(execution)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGSTOP if kind == "frozen" else signal.SIGKILL)
    time.sleep(1.5)
    out: dict[str, Any] = {"t0": t0}
    if kind == "frozen" and reflex is not None:  # resumed, it hears of the reflex and ends
        proc.send_signal(signal.SIGCONT)
        out["client_exit_after_resume"] = proc.wait(timeout=20)
    proc.kill()  # (never resumed without the reflex: a resumed position motion runs away)
    proc.wait()
    return out


def failure(kind: str, execution: str, reflex: int | None, tmp: Path) -> dict[str, Any]:
    """One failure on franky-sim with its own record of the arm, timed from the fault: the
    arm's speed before and 0.3-1.5 s after, when it was still, what the client saw."""
    from assistron.robots.franky_sim import FrankySim, speed_between, still_after

    trace = tmp / f"{kind}-{execution}-{reflex}.bin"
    with FrankySim(trace=trace, communication_reflex_ms=reflex) as sim:
        if kind in ("frozen", "killed"):
            out = _process(kind, execution, reflex)
        elif kind == "stall":
            out = _in_process(execution, lambda: None, stop_at=20)
        else:
            out = _in_process(execution, sim.cut_cable if kind == "cable" else sim.kill)
            time.sleep(1.0)
        arm = sim.trace()
    t0 = out.pop("t0")
    stop = still_after(arm, t0)
    return {
        **out,
        "arm_speed_before_rad_s": round(speed_between(arm, t0 - 0.4, t0), 4),
        "arm_speed_0.3_to_1.5_s_after_rad_s": None
        if kind == "sim_killed"
        else round(speed_between(arm, t0 + 0.3, t0 + 1.5), 4),
        "arm_still_after_s_wall": None if stop is None else round(stop[0], 3),
        "arm_still_after_s_arm_clock": None if stop is None else round(stop[1], 3),
    }


def failures(tmp: Path) -> dict[str, Any]:
    """Every failure in both executions, on franky-sim as published and with the FR3's
    communication reflex emulated (20 ms)."""
    from assistron.robots.franky_sim import FR3_MISSED_COMMANDS

    out: dict[str, Any] = {}
    for reflex in (None, FR3_MISSED_COMMANDS):
        for kind in FAILURES:
            for execution in ("velocity", "position"):
                if kind == "sim_killed" and reflex is not None:
                    continue  # nothing left to reflex
                name = f"{kind}_{execution}" + ("" if reflex is None else "_fr3_reflex")
                out[name] = failure(kind, execution, reflex, tmp)
    return out


CHUNK = ROOT / "benchmarks" / "data" / "droid_chunk.json"


def droid_paths_doc() -> dict[str, Any]:
    """robot.json's ``droid_paths``: the chunk, the rule, and both executions at DROID's own
    scale (speed 1), the authors' third, and 0.2 (no step slowed by the safety filter), plus
    DROID's literal rule (targets from the measured joints) at the authors' speed."""
    doc = json.loads(CHUNK.read_text())
    out: dict[str, Any] = {
        "chunk": doc["about"],
        "chunk_max_abs_action": doc["max_abs_joint"],
        "rule": "DROID action v -> v x 3 rad/s x speed (max-norm first), the safety filter of the "
        "FR3 at dynamics 0.2 (caps 0.2175-0.261 rad/s), then FrankaRobot.act at 15 Hz: velocity "
        "execution = a JointVelocityMotion per tick; position = a target one step ahead of the "
        "joints the controller tracks, with the step's velocity as feed-forward",
        "paths": "model = the start plus one step of each asked velocity (DROID's targets "
        "chained); after_safety = the same with the filtered velocities; executed = measured",
    }
    out.update(droid_paths((1.0, 1 / 3, 0.2)))
    out.update(droid_paths((1 / 3,), target_from="measured"))
    return out


def droid_paths(speeds: tuple[float, ...], target_from: str = "desired") -> dict[str, Any]:
    """The recorded DROID chunk on franky-sim in both executions at each speed factor, with the
    shipped dynamics factor (0.2) and the safety filter's half speed: commanded vs executed."""
    from assistron.robots.franka import FrankaOptions, FrankaRobot
    from assistron.robots.franky_sim import FrankySim

    actions, out = read_droid_chunk(CHUNK), {}
    executions = ("velocity", "position") if target_from == "desired" else ("position",)
    options = FrankaOptions(gripper=False, target_from=target_from)
    for execution in executions:
        for speed in speeds:
            with FrankySim():
                robot = FrankaRobot("127.0.0.1", options, execution=execution)
                try:
                    run = execute_chunk(robot, actions, speed)
                finally:
                    robot.close()
            suffix = "" if target_from == "desired" else "_targets_from_measured_joints"
            out[f"{execution}_speed_{speed:.3g}{suffix}"] = path_comparison(run)
    return out


PARTS = ("io", "motion", "loop", "failures", "droid_paths")


def measure(parts: tuple[str, ...], args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """The named parts of the benchmark (``PARTS``), each on fresh franky-sims."""
    from assistron.robots.franky_sim import FrankySim

    out: dict[str, Any] = {}
    if "io" in parts or "loop" in parts:
        videos = _videos(tmp)
        cams = [f"exterior=file:{videos['exterior']}", f"wrist=file:{videos['wrist']}"]
    if "io" in parts:
        with FrankySim():
            out["io_no_cameras"] = io_cost(None, args.ticks)
        with FrankySim():
            out["io_two_file_cameras"] = io_cost(cams, args.ticks)
    if "motion" in parts:
        with FrankySim():
            out["motion"] = latency_and_stop(args.repeats)
    if "loop" in parts:
        with FrankySim():
            out["loop_alone"] = jitter(videos, args.seconds, busy=False)
        with FrankySim():
            out["loop_beside_one_busy_process"] = jitter(videos, args.seconds, busy=True)
    if "failures" in parts:
        out["failures"] = {"load_average_at_start": os.getloadavg(), **failures(tmp)}
    if "droid_paths" in parts:
        out["droid_paths"] = {"load_average_at_start": os.getloadavg(), **droid_paths_doc()}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="paced loop per condition")
    p.add_argument("--ticks", type=int, default=300, help="ticks of the I/O measurement")
    p.add_argument("--repeats", type=int, default=6)
    p.add_argument("--only", nargs="*", choices=PARTS, default=None, help="parts to re-measure")
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    import torch

    from assistron.util.machine import cpu_name

    torch.set_num_threads(1)
    load0, t0 = os.getloadavg(), time.monotonic()
    parts = tuple(args.only or PARTS)
    with tempfile.TemporaryDirectory(prefix="robot-bench-") as tmp:
        out = measure(parts, args, Path(tmp))
    hardware = {
        "cpu": cpu_name(),
        "logical_cpus": os.cpu_count(),
        "load_average_at_start": load0,
        "load_average_at_end": os.getloadavg(),
        "wall_s": time.monotonic() - t0,
    }
    doc = {
        "hardware": hardware,
        "setup": "franky-control 2.0.0 -> franky-sim 1.0.4 (MuJoCo FR3, own process, loopback), "
        "RealtimeConfig.Ignore, dynamics factor 0.2; the loop: Assistron with the shipped "
        "models, two file-backed cameras, a scripted pad",
        **out,
    }
    if args.only and args.out.exists():  # a subset re-measured: keep the rest, say when
        for part in out.values():
            if isinstance(part, dict):
                part["hardware"] = hardware
        doc = {**json.loads(args.out.read_text()), **out}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(doc, indent=2))
    _print(out)
    print(f"wrote {args.out}")
    return 0


def _print(out: dict[str, Any]) -> None:
    print(f"{'measurement':40} {'p50':>9} {'p99':>9}")
    for name in ("io_no_cameras", "io_two_file_cameras"):
        if name in out:
            d = out[name]["act_ms"]
            print(f"{name + ' act (ms)':40} {d['p50']:9.2f} {d['p99']:9.2f}")
    for name in ("loop_alone", "loop_beside_one_busy_process"):
        if name in out:
            d = out[name]["jitter_ms"]
            print(
                f"{name + ' jitter (ms)':40} {d['p50']:9.2f} {d['p99']:9.2f}  "
                f"missed {out[name]['miss_rate']:.1%}"
            )
    for name, row in out.get("failures", {}).items():
        if isinstance(row, dict):
            print(f"{name:40} still after {row.get('arm_still_after_s_wall')} s (wall)")
    for name, row in out.get("droid_paths", {}).items():
        if isinstance(row, dict) and "executed_over_safety" in row:
            print(f"{name:40} executed / after-safety {row['executed_over_safety']}")


if __name__ == "__main__":
    sys.exit(main())
