"""``assistron run --device gamepad ...`` with an SDL virtual pad in the process (for
``test_run_desktop.py``): ``python gamepad_run.py N run ARGS...``. The pad is attached before
the run opens it; a thread waits for the first rumble (the detector's handover), holds LB (up)
until N ticks of the log carried it, lets go and ends the run with Ctrl-C (SIGINT), as a person
does. The rumble requests the pad received go to ``OUT/rumbles.txt`` (one low-motor level
each)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: helpers

from assistron.app import cli
from assistron.teleop.devices import init_pygame
from assistron.teleop.mapping import axes_from_controls, neutral_frame
from desktop_helpers import driven_ticks
from virtual_pad import VirtualPad


def drive(pad: VirtualPad, out: Path, ticks: int) -> None:
    deadline = time.monotonic() + 240
    while not pad.rumbles and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)
    pad.set(*axes_from_controls(pressed=["lb"]))
    while driven_ticks(out) < ticks and time.monotonic() < deadline:
        time.sleep(0.05)
    pad.set(*neutral_frame())
    time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGINT)


def main(argv: list[str]) -> int:
    ticks, argv = int(argv[0]), argv[1:]
    out = Path(argv[argv.index("--out") + 1])
    init_pygame()
    pad = VirtualPad(name="Xbox 360 Controller")
    threading.Thread(target=drive, args=(pad, out, ticks), daemon=True).start()
    try:
        return cli.main(argv)
    finally:
        out.mkdir(parents=True, exist_ok=True)
        (out / "rumbles.txt").write_text(" ".join(str(low) for _, low, _ in pad.rumbles))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
