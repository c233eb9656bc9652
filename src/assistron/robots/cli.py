"""``assistron robot ...``: the arms Assistron knows, a connection check, and franky-sim.

* ``robot info [NAME]``: a spec's numbers (limits, workspace box, control rate);
* ``robot check franka:HOST[?...]``: connect, read the joints and the gripper, move nothing;
* ``robot sim [--host 127.0.0.1]``: franky-sim's FR3 on loopback until Ctrl-C, for
  ``--robot franka:127.0.0.1`` without an arm.
"""

from __future__ import annotations

import argparse
import json
import logging

from assistron.robots.registry import ROBOT_HELP

_log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robot", help="robot specs, a connection check, franky-sim")
    s = p.add_subparsers(dest="robot_command", metavar="COMMAND", required=True)
    info = s.add_parser("info", help="a robot spec's numbers (default: every arm)")
    info.add_argument("name", nargs="?", default=None, help="sim, panda or fr3")
    info.set_defaults(func=_info)
    check = s.add_parser("check", help="connect to an arm and read its state (moves nothing)")
    check.add_argument("robot", help=ROBOT_HELP)
    check.set_defaults(func=_check)
    sim = s.add_parser("sim", help="franky-sim's FR3 on loopback (libfranka protocol)")
    sim.add_argument("--host", default="127.0.0.1", help="loopback address to serve on")
    sim.set_defaults(func=_sim)


def _info(args: argparse.Namespace) -> int:
    import assistron.sim.robot  # noqa: F401  (registers the simulated table's arm)
    from assistron.robot_specs import get_robot_spec, robot_spec_names

    names = [args.name] if args.name else list(robot_spec_names())
    for name in names:
        spec = get_robot_spec(name)
        row = {k: v for k, v in spec.__dict__.items() if k != "kinematics"}
        print(json.dumps(row, indent=1))
    return 0


def _check(args: argparse.Namespace) -> int:
    import numpy as np

    from assistron.robots.registry import RobotContext, make_robot

    robot = make_robot(args.robot, RobotContext(render=False))
    try:
        obs = robot.reset().observation
        q = np.round(np.asarray(obs["joint_position"], dtype=float), 4).tolist()
        grip = float(np.asarray(obs["gripper_position"]).reshape(-1)[0])
        print(f"{robot.spec.name}: joints {q} rad, gripper {grip:.2f} (0 open .. 1 closed)")
    finally:
        robot.close()
    return 0


def _sim(args: argparse.Namespace) -> int:
    from assistron.robot_specs import FR3
    from assistron.robots.franky_sim import serve

    _log.info("franky-sim FR3 on %s: --robot franka:%s (Ctrl-C to stop)", args.host, args.host)
    serve(args.host, FR3.home)
    return 0
