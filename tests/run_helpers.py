"""An ``assistron run`` child process (Direct, no voice, no viewer) whose gamepad holds the
left stick forward: the scripted device is patched in before the command line runs, so the
tests can signal or kill a run that is moving the arm."""

from __future__ import annotations

import sys
from pathlib import Path

_CHILD = """
import sys
from assistron.app import cli
from assistron.app import run
from assistron.teleop.devices import ScriptedTeleop
from assistron.teleop.mapping import axes_from_controls
push = axes_from_controls(left=(0.0, {push}))
run._device = lambda args: ScriptedTeleop([push], on_end="hold")
sys.exit(cli.main(sys.argv[1:]))
"""


def pushing_run(out: Path, push: float = 1.0, seconds: float = 60.0) -> list[str]:
    """The command line of that child, writing to ``out``."""
    child = _CHILD.format(push=push)
    return [
        sys.executable,
        "-c",
        child,
        "run",
        "--method",
        "direct",
        "--no-voice",
        "--viewer",
        "off",
        "--seconds",
        str(seconds),
        "--out",
        str(out),
    ]
