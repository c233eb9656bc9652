"""franky-sim on loopback: a MuJoCo FR3 that speaks libfranka's network protocol, in a process
of its own (its 1 kHz loop must not share a GIL with the control loop), for tests, benchmarks
and ``--robot franka:127.0.0.1`` without an arm (``assistron robot sim`` serves one until Ctrl-C).

:class:`FrankySim` starts and stops it from Python. Fault injection: ``SIGUSR1`` makes the server
report a reflex as the controller does once the arm moves (Move answered ``kReflexAborted``, mode
``kReflex``, ``cartesian_reflex`` set, new Moves rejected until automatic error recovery);
``SIGUSR2`` (:meth:`FrankySim.cut_cable`) drops every packet both ways while the simulation steps
on with the last command (:func:`_inject_reflexes`). ``FrankySim(trace=PATH)`` appends, every 5 ms
of simulated time, the wall clock (``time.monotonic``), the server's clock and the arm's joint
positions and velocities (:data:`TRACE_FIELDS`), read back with :meth:`FrankySim.trace`; why
these exist: ``docs/decisions.md``.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

from assistron.errors import ConfigError

__all__ = ["FrankySim", "speed_between", "still_after"]

_log = logging.getLogger(__name__)
READY = "FRANKY-SIM READY"
CARTESIAN_REFLEX = 7
"""Index of ``cartesian_reflex`` in libfranka's 41 error flags."""
COMMUNICATION_REFLEX = 25
"""Index of ``communication_constraints_violation`` in libfranka's 41 error flags."""
FR3_MISSED_COMMANDS = 20
"""Consecutive 1 ms cycles without a command after which a physical FR3 aborts the motion with
``communication_constraints_violation`` (Polymetis' troubleshooting guide: 20 in a row)."""
TRACE_EVERY = 5
"""Simulated milliseconds between two rows of the arm's record."""
TRACE_FIELDS = 16
"""A row: wall clock (s), the simulator's clock (s), 7 joint positions, 7 joint velocities."""


class FrankySim:
    """franky-sim serving one FR3 on ``host`` in a subprocess (context manager).

    ``initial_q``: the arm's start pose (default: the FR3 spec's home). ``start`` waits until the
    server listens; ``kill`` ends it at once (SIGKILL: a simulator that dies mid-run);
    ``inject_reflex`` makes it report a reflex error; ``trace``: a file for the arm's own record
    (module docstring); ``communication_reflex_ms``: emulate the physical FR3's communication
    reflex after that many 1 ms cycles without a command (:data:`FR3_MISSED_COMMANDS` is the
    FR3's; None: franky-sim as published, which has none and keeps the last command).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        initial_q: Sequence[float] | None = None,
        timeout_s: float = 60.0,
        trace: str | os.PathLike | None = None,
        communication_reflex_ms: int | None = None,
    ) -> None:
        from assistron.core.robot_specs import FR3

        self.host, self.timeout_s = host, timeout_s
        self.initial_q = tuple(FR3.home if initial_q is None else initial_q)
        self.trace_path = None if trace is None else os.fspath(trace)
        self.communication_reflex_ms = communication_reflex_ms
        self.proc: subprocess.Popen | None = None

    def start(self) -> FrankySim:
        cmd = [
            sys.executable,
            "-m",
            "assistron.robots.franky_sim",
            "--host",
            self.host,
            "--q",
            ",".join(f"{x:.6f}" for x in self.initial_q),
            *([] if self.trace_path is None else ["--trace", self.trace_path]),
            *(
                []
                if communication_reflex_ms_arg(self.communication_reflex_ms) is None
                else ["--communication-reflex", str(self.communication_reflex_ms)]
            ),
        ]
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        atexit.register(self.kill)  # never leave a simulator holding the port
        deadline = time.monotonic() + self.timeout_s
        lines: list[str] = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()  # type: ignore[union-attr]
            if not line and self.proc.poll() is not None:
                break
            lines.append(line)
            if line.startswith(READY):
                return self
        self.kill()
        raise ConfigError(f"franky-sim did not start on {self.host}: {''.join(lines)[-2000:]}")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def inject_reflex(self) -> None:
        os.kill(self.pid, signal.SIGUSR1)

    def cut_cable(self) -> None:
        os.kill(self.pid, signal.SIGUSR2)

    def trace(self) -> dict[str, Any]:
        """The arm's record so far: ``wall`` and ``sim`` (n,) seconds, ``q`` and ``dq`` (n, 7)."""
        import numpy as np

        if self.trace_path is None:
            raise ValueError("this simulator keeps no record: FrankySim(trace=PATH)")
        raw = np.fromfile(self.trace_path, dtype=np.float64)
        rows = raw[: raw.size - raw.size % TRACE_FIELDS].reshape(-1, TRACE_FIELDS)
        return {"wall": rows[:, 0], "sim": rows[:, 1], "q": rows[:, 2:9], "dq": rows[:, 9:16]}

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()

    def __enter__(self) -> FrankySim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _inject_reflexes(robot_server: Any, communication_ms: int | None = None) -> Any:
    """Make ``robot_server`` (franky-sim's FrankaRobotServer) able to report a reflex on
    SIGUSR1 (a collision) and, with ``communication_ms``, the FR3's communication reflex when a
    moving arm gets no command for that many of its 1 ms steps, and able to drop every packet
    both ways (a pulled cable); returns the handlers of SIGUSR1 (a reflex) and SIGUSR2 (the
    cable). See the module docstring for what the client sees."""
    from franky_sim import franka_robot_protocol as proto

    state: dict[str, Any] = {"reflex": None, "pending": None, "missed": 0, "cut": False}
    cls = type(robot_server)

    def robot_state(self: Any) -> Any:
        out = cls.robot_state.fget(self)
        if state["reflex"] is None:
            return out
        flags = tuple(i == state["reflex"] for i in range(41))
        return out.replace(
            robot_mode=proto.RobotMode.kReflex,
            errors=flags,
            reflex_reason=flags,
            current_errors=flags,
            last_motion_errors=flags,
        )

    def process_commands(self: Any) -> None:
        if state["cut"]:  # nothing arrives: the last command stays in force
            self._pre_process_commands()
            self._post_process_commands()
        else:
            cls.process_commands(self)
        fresh = self._FrankaRobotServer__has_new_command
        state["missed"] = 0 if fresh or not self.current_motion_id else state["missed"] + 1
        if communication_ms is not None and state["missed"] >= communication_ms:
            state["pending"], state["missed"] = COMMUNICATION_REFLEX, 0
            _log.warning("franky-sim: no command for %d ms: communication reflex", communication_ms)
        if state["pending"] is not None and self.current_motion_id:  # it strikes a moving arm
            state["pending"], state["reflex"] = None, state["pending"]
            if not state["cut"]:
                proto.BaseCommand.send_response(
                    self._tcp_socket,
                    proto.RobotCommand.kMove,
                    self.current_motion_id,
                    proto.MoveStatus.kReflexAborted,
                )
            self.stop_motion(send_preemption_signal=False)
            self.reset_current_motion_id()

    robot_server.__class__ = type(
        "ReflexingRobotServer",
        (cls,),
        {
            "robot_state": property(robot_state),
            "process_commands": process_commands,
            "send_state": lambda self: None if state["cut"] else cls.send_state(self),
        },
    )
    recover, move = proto.AutomaticErrorRecoveryCommand.handle, proto.MoveCommand.handle

    def handle_recovery(self: Any, server: Any) -> None:
        state["reflex"] = None
        _log.warning("franky-sim: automatic error recovery, reflex cleared")
        recover(self, server)

    def handle_move(self: Any, server: Any) -> None:
        if state["reflex"] is not None:  # in Reflex mode no motion starts until recovered
            self.reply(proto.MoveStatus.kCommandNotPossibleRejected)
            return
        move(self, server)

    proto.AutomaticErrorRecoveryCommand.handle = handle_recovery
    proto.MoveCommand.handle = handle_move
    return (
        lambda *_: state.update(pending=CARTESIAN_REFLEX),
        lambda *_: state.update(cut=True),
    )


def still_after(
    trace: dict[str, Any], since: float, still: float = 0.01, window_s: float = 0.02
) -> tuple[float, float] | None:
    """``(wall s, simulated s)`` from the wall-clock moment ``since`` until the arm in
    ``trace`` (:meth:`FrankySim.trace`) is still: every joint under ``still`` rad/s, from
    positions ``window_s`` of simulated time apart; None if it never is."""
    import numpy as np

    wall, sim, q = trace["wall"], trace["sim"], trace["q"]
    lag = max(1, round(window_s / (1e-3 * TRACE_EVERY)))
    if len(sim) <= lag:
        return None
    speed = np.abs(q[lag:] - q[:-lag]).max(axis=1) / (sim[lag:] - sim[:-lag])
    after = np.nonzero((wall[:-lag] >= since) & (speed < still))[0]
    if after.size == 0:
        return None
    i = int(after[0])
    first = int(np.searchsorted(wall, since))
    return float(wall[i] - since), float(sim[i] - sim[min(first, len(sim) - 1)])


def speed_between(trace: dict[str, Any], start: float, end: float) -> float:
    """The arm's largest joint speed (rad/s) over the wall-clock span ``start .. end``: its
    travel divided by the simulated time between the two rows (0 with too few rows)."""
    import numpy as np

    wall, sim, q = trace["wall"], trace["sim"], trace["q"]
    i, j = np.searchsorted(wall, [start, end])
    j = min(int(j), len(wall) - 1)
    if j - i < 2 or sim[j] <= sim[i]:
        return 0.0
    return float(np.abs(q[j] - q[i]).max() / (sim[j] - sim[i]))


def _record(sim: Any, path: str) -> Any:
    """Append the arm's row (module docstring) every ``TRACE_EVERY`` steps of ``sim``."""
    import numpy as np

    out = open(path, "ab", buffering=0)  # open for the server's lifetime
    steps = [0]

    def callback(_: Any) -> None:
        steps[0] += 1
        if steps[0] % TRACE_EVERY:
            return
        state = sim.robots[0].inner_state
        row = np.array([time.monotonic(), 1e-3 * steps[0], *state.q, *state.dq], np.float64)
        out.write(row.tobytes())

    return callback


def communication_reflex_ms_arg(value: int | None) -> int | None:
    """``value`` checked: None, or a whole number of milliseconds >= 1."""
    if value is not None and (int(value) != value or value < 1):
        raise ConfigError(f"the communication reflex needs >= 1 ms without commands; got {value}")
    return value


def serve(
    host: str,
    initial_q: Sequence[float],
    trace: str | None = None,
    communication_reflex_ms: int | None = None,
) -> None:
    """Run franky-sim's MuJoCo FR3 on ``host`` until SIGTERM / Ctrl-C (recording the arm's
    state to ``trace`` if given; emulating the FR3's communication reflex after
    ``communication_reflex_ms`` missed commands if given)."""
    import franky_sim
    from franky_sim.mujoco_simulator import MujocoSimulator

    with MujocoSimulator(enable_visualization=False) as sim:
        sim.add_robot(initial_q=tuple(initial_q))
        if trace is not None:
            sim.register_post_step_callback(_record(sim, trace))
        with franky_sim.SimulationServer(sim, hostname_candidates=[host]) as server:
            reflex, cut = _inject_reflexes(server.robot_servers[0], communication_reflex_ms)
            signal.signal(signal.SIGUSR1, reflex)
            signal.signal(signal.SIGUSR2, cut)
            signal.signal(signal.SIGTERM, lambda *_: setattr(server, "running", False))
            print(f"{READY} {host}", flush=True)
            try:
                server.run_forever()
            except KeyboardInterrupt:
                pass


def main(argv: Sequence[str] | None = None) -> None:
    from assistron.core.robot_specs import FR3

    p = argparse.ArgumentParser(description="franky-sim's FR3 on loopback (libfranka protocol)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument(
        "--q",
        default=",".join(str(x) for x in FR3.home),
        help="initial joint positions, 7 comma-separated radians",
    )
    p.add_argument("--trace", default=None, help="append the arm's state to this file")
    p.add_argument("--communication-reflex", type=int, default=None, metavar="MS")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    q = [float(x) for x in args.q.split(",")]
    serve(args.host, q, args.trace, communication_reflex_ms_arg(args.communication_reflex))


if __name__ == "__main__":
    main()
