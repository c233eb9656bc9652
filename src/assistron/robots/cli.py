"""``assistron robot ...``: the arms Assistron knows, a connection check, and franky-sim.

* ``robot info [NAME]``: a spec's numbers (limits, workspace box, control rate);
* ``robot check franka:HOST[?...]``: connect, read the joints and the gripper, move nothing;
* ``robot home franka:HOST [--pose droid|home|Q1,...,Q7] [--yes]``: after the person confirms,
  move the arm to a start pose at a tenth of its limits (:mod:`.home`; DROID's by default);
* ``robot sim [--host 127.0.0.1]``: franky-sim's FR3 on loopback until Ctrl-C, for
  ``--robot franka:127.0.0.1`` without an arm.
"""

from __future__ import annotations

import argparse
import json
import logging

import numpy as np

from assistron.robots.registry import robot_help

_log = logging.getLogger(__name__)


def _spec_help() -> str:
    import assistron.sim.robot  # noqa: F401  (registers the simulated table's spec)
    from assistron.core.robot_specs import ROBOT_SPECS

    return ROBOT_SPECS.help_text()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robot", help="robot specs, a connection check, franky-sim")
    s = p.add_subparsers(dest="robot_command", metavar="COMMAND", required=True)
    info = s.add_parser("info", help="a robot spec's numbers (default: every arm)")
    info.add_argument("name", nargs="?", default=None, help=_spec_help())
    info.set_defaults(func=_info)
    check = s.add_parser("check", help="connect to an arm and read its state (moves nothing)")
    check.add_argument("robot", help=robot_help())
    check.set_defaults(func=_check)
    home = s.add_parser("home", help="move an arm to a start pose (asks first)")
    home.add_argument("robot", help=robot_help())
    home.add_argument(
        "--pose",
        default="droid",
        help="droid (DROID's start pose, where DROID policies begin), home (the arm's own) "
        "or Q1,...,Q7 in radians",
    )
    home.add_argument("--yes", action="store_true", help="do not ask before moving")
    home.set_defaults(func=_home)
    sim = s.add_parser("sim", help="franky-sim's FR3 on loopback (libfranka protocol)")
    sim.add_argument("--host", default="127.0.0.1", help="loopback address to serve on")
    sim.add_argument(
        "--communication-reflex",
        type=int,
        nargs="?",
        const=20,
        default=None,
        metavar="MS",
        help="emulate the FR3's communication reflex: abort a motion after MS ms without "
        "commands (default 20, the FR3's; franky-sim itself has none)",
    )
    sim.set_defaults(func=_sim)


def _info(args: argparse.Namespace) -> int:
    import assistron.sim.robot  # noqa: F401  (registers the simulated table's arm)
    from assistron.core.robot_specs import get_robot_spec, robot_spec_names

    names = [args.name] if args.name else list(robot_spec_names())
    for name in names:
        spec = get_robot_spec(name)
        row = {k: v for k, v in spec.__dict__.items() if k != "kinematics"}
        print(json.dumps(row, indent=1))
    return 0


def _check(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from assistron.robots.registry import RobotContext, make_robot, parse_robot

    target = parse_robot(args.robot)
    if target.backend == "franka" and "homing" not in target.options:  # moves nothing: the
        target = replace(target, options={**target.options, "homing": "off"})  # fingers too
    robot = make_robot(target, RobotContext(render=False))
    try:
        obs = robot.reset().observation
        q = np.round(np.asarray(obs["joint_position"], dtype=float), 4).tolist()
        grip = float(np.asarray(obs["gripper_position"]).reshape(-1)[0])
        print(f"{robot.spec.name}: joints {q} rad, gripper {grip:.2f} (0 open .. 1 closed)")
    finally:
        robot.close()
    return 0


def _home(args: argparse.Namespace) -> int:
    from assistron.robots.home import confirm_and_home, start_pose
    from assistron.robots.registry import RobotContext, make_robot, parse_robot

    if parse_robot(args.robot).backend == "sim":
        from assistron.core.robot_specs import FR3

        start_pose(args.pose, FR3)  # a bad pose is named before the error about the table
    robot = make_robot(args.robot, RobotContext(render=False, execution="position"))
    try:
        q = confirm_and_home(robot, args.pose, yes=args.yes)
        print(f"{robot.spec.name}: at {args.pose}, joints {np.round(q, 4).tolist()} rad")
    finally:
        robot.close()
    return 0


def _sim(args: argparse.Namespace) -> int:
    from assistron.core.robot_specs import FR3
    from assistron.robots.franky_sim import communication_reflex_ms_arg, serve

    reflex = communication_reflex_ms_arg(args.communication_reflex)
    _log.info("franky-sim FR3 on %s: --robot franka:%s (Ctrl-C to stop)", args.host, args.host)
    serve(args.host, FR3.home, communication_reflex_ms=reflex)
    return 0
