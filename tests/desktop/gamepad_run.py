"""``assistron run --device gamepad ...`` with an SDL virtual pad in the process (for
``test_run_desktop.py``): the pad is attached before the run opens it; a thread waits for the
first rumble (the detector's handover), then holds LB (up) for 2 s. The rumble
requests the pad received are written to ``OUT/rumbles.txt`` (one low-motor level each)."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: virtual_pad

from assistron import cli
from assistron.teleop.devices import init_pygame
from assistron.teleop.mapping import axes_from_controls, neutral_frame
from virtual_pad import VirtualPad


def drive(pad: VirtualPad) -> None:
    deadline = time.monotonic() + 60
    while not pad.rumbles and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.5)
    axes, buttons = axes_from_controls(pressed=["lb"])
    pad.set(axes, buttons)
    time.sleep(2.0)
    pad.set(*neutral_frame())


def main(argv: list[str]) -> int:
    out = Path(argv[argv.index("--out") + 1])
    init_pygame()
    pad = VirtualPad(name="Xbox 360 Controller")
    threading.Thread(target=drive, args=(pad,), daemon=True).start()
    try:
        return cli.main(argv)
    finally:
        out.mkdir(parents=True, exist_ok=True)
        (out / "rumbles.txt").write_text(" ".join(str(low) for _, low, _ in pad.rumbles))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
