"""A real X server (Xvfb) for the desktop tests, started on a free display and stopped after
them (Debian's ``xvfb``; ``scripts/setup.sh`` installs it with ``xdotool``)."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator

import pytest


@pytest.fixture(scope="session")
def xserver() -> Iterator[str]:
    """The DISPLAY of a fresh Xvfb (1280 x 1024, 24 bit, no TCP)."""
    if shutil.which("Xvfb") is None or shutil.which("xdotool") is None:
        pytest.skip("Xvfb / xdotool not installed (scripts/setup.sh installs them: xvfb xdotool)")
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", "1", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        number = proc.stdout.readline().strip()  # type: ignore[union-attr]
        assert number.isdigit(), "Xvfb did not report a display number"
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)
