"""franky-sim on loopback: a MuJoCo FR3 that speaks libfranka's network protocol, in a process
of its own (its 1 kHz loop must not share a GIL with the control loop), for tests, benchmarks
and trying ``--robot franka:127.0.0.1`` without an arm::

    assistron robot sim                       # serves an FR3 on 127.0.0.1 until Ctrl-C
    assistron run --robot franka:127.0.0.1 --camera exterior=file:ext.mp4 --camera wrist=...

:class:`FrankySim` starts and stops it from Python. franky-sim simulates no error states; to test
how Assistron handles a reflex, ``SIGUSR1`` makes this server report one the way the controller
does, as soon as the arm moves: the running Move command is answered ``kReflexAborted``, the
robot mode becomes
``kReflex`` and the ``cartesian_reflex`` error flag is set, and new Move commands are rejected,
until the client asks for automatic error recovery (:func:`_inject_reflexes`).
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

__all__ = ["FrankySim"]

_log = logging.getLogger(__name__)
READY = "FRANKY-SIM READY"
CARTESIAN_REFLEX = 7
"""Index of ``cartesian_reflex`` in libfranka's 41 error flags."""


class FrankySim:
    """franky-sim serving one FR3 on ``host`` in a subprocess (context manager).

    ``initial_q``: the arm's start pose (default: the FR3 spec's home). ``start`` waits until the
    server listens; ``kill`` ends it at once (SIGKILL: a simulator that dies mid-run);
    ``inject_reflex`` makes it report a reflex error.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        initial_q: Sequence[float] | None = None,
        timeout_s: float = 60.0,
    ) -> None:
        from assistron.robot_specs import FR3

        self.host, self.timeout_s = host, timeout_s
        self.initial_q = tuple(FR3.home if initial_q is None else initial_q)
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


def _inject_reflexes(robot_server: Any) -> Any:
    """Make ``robot_server`` (franky-sim's FrankaRobotServer) able to report a reflex on
    SIGUSR1; returns the handler. See the module docstring for what the client sees."""
    from franky_sim import franka_robot_protocol as proto

    state = {"reflex": False, "pending": False}
    cls = type(robot_server)

    def robot_state(self: Any) -> Any:
        out = cls.robot_state.fget(self)
        if not state["reflex"]:
            return out
        flags = tuple(i == CARTESIAN_REFLEX for i in range(41))
        return out.replace(
            robot_mode=proto.RobotMode.kReflex,
            errors=flags,
            reflex_reason=flags,
            current_errors=flags,
            last_motion_errors=flags,
        )

    def process_commands(self: Any) -> None:
        cls.process_commands(self)
        if state["pending"] and self.current_motion_id:  # a reflex strikes a moving arm
            state["pending"], state["reflex"] = False, True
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
        },
    )
    recover, move = proto.AutomaticErrorRecoveryCommand.handle, proto.MoveCommand.handle

    def handle_recovery(self: Any, server: Any) -> None:
        state["reflex"] = False
        _log.warning("franky-sim: automatic error recovery, reflex cleared")
        recover(self, server)

    def handle_move(self: Any, server: Any) -> None:
        if state["reflex"]:  # a controller in Reflex mode starts no motion until recovered
            self.reply(proto.MoveStatus.kCommandNotPossibleRejected)
            return
        move(self, server)

    proto.AutomaticErrorRecoveryCommand.handle = handle_recovery
    proto.MoveCommand.handle = handle_move
    return lambda *_: state.update(pending=True)


def serve(host: str, initial_q: Sequence[float]) -> None:
    """Run franky-sim's MuJoCo FR3 on ``host`` until SIGTERM / Ctrl-C."""
    import franky_sim
    from franky_sim.mujoco_simulator import MujocoSimulator

    with MujocoSimulator(enable_visualization=False) as sim:
        sim.add_robot(initial_q=tuple(initial_q))
        with franky_sim.SimulationServer(sim, hostname_candidates=[host]) as server:
            signal.signal(signal.SIGUSR1, _inject_reflexes(server.robot_servers[0]))
            signal.signal(signal.SIGTERM, lambda *_: setattr(server, "running", False))
            print(f"{READY} {host}", flush=True)
            try:
                server.run_forever()
            except KeyboardInterrupt:
                pass


def main(argv: Sequence[str] | None = None) -> None:
    from assistron.robot_specs import FR3

    p = argparse.ArgumentParser(description="franky-sim's FR3 on loopback (libfranka protocol)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument(
        "--q",
        default=",".join(str(x) for x in FR3.home),
        help="initial joint positions, 7 comma-separated radians",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    serve(args.host, [float(x) for x in args.q.split(",")])


if __name__ == "__main__":
    main()
