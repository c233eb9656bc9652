"""The ``assistron`` command line.

Each command group lives in its own module, which exposes ``register(subparsers)`` and keeps
heavy imports (torch, mujoco) inside its handlers so that ``assistron --help`` stays fast.
A handler is stored as ``func`` on the parsed namespace and returns an exit code.

Errors: a :class:`assistron.errors.UserError` (bad flag, missing file, wrong checkpoint; its
message names the fix) prints one line and exits with status 2. Anything else is a bug or a
fault and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from assistron.errors import UserError

# command group -> module exposing ``register(subparsers)``
COMMAND_MODULES: tuple[str, ...] = (
    "assistron.app.demo",
    "assistron.app.run",
    "assistron.sim.cli",
    "assistron.experiments.cli",
    "assistron.voice.cli",
    "assistron.detector.cli",
    "assistron.policies.training.cli",
    "assistron.serving.cli",
    "assistron.viz.cli",
    "assistron.robots.cli",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every registered command group."""
    parser = argparse.ArgumentParser(
        prog="assistron",
        description="Bayesian shared autonomy with off-the-shelf flow-matching VLAs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``assistron`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s", stream=sys.stderr)
    logging.getLogger("assistron").setLevel(logging.INFO)  # our messages; others only warn
    try:
        return int(args.func(args) or 0)
    except UserError as exc:  # a mistake the user can fix: the message names the fix
        print(f"assistron: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("assistron: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
