"""Helpers for the desktop tests (``tests/desktop``): drive ``assistron run`` on a real X server.

The server (``tests/desktop/conftest.py``) is started by the tests (Debian's ``xvfb``),
on a free display number, and stopped after the tests. Keys go to the keyboard window through the
X test extension (``xdotool``), screenshots come from the server itself (Pillow's XCB grab).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ASSISTRON = str(Path(sys.executable).parent / "assistron")


def desktop_env(display: str) -> dict[str, str]:
    """The environment of a person's desktop session: a DISPLAY, SDL free to open windows."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SDL_")}
    env.update(DISPLAY=display, OMP_NUM_THREADS="1")
    return env


def xdo(display: str, *args: str, timeout: float = 60.0) -> str:
    out = subprocess.run(
        ["xdotool", *args],
        env={**os.environ, "DISPLAY": display},
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert out.returncode == 0, f"xdotool {' '.join(args)}: {out.stderr}"
    return out.stdout.strip()


def screenshot(display: str):  # -> PIL.Image
    from PIL import ImageGrab

    return ImageGrab.grab(xdisplay=display)


def distinct_colours(image, box: tuple[int, int, int, int] | None = None) -> int:
    arr = np.asarray(image.crop(box) if box else image).reshape(-1, 3)
    return len(np.unique(arr, axis=0))


def read_log(out: Path, seed: int = 0) -> list[dict]:
    lines = (out / f"episode_seed{seed}.jsonl").read_text().splitlines()
    return [json.loads(x) for x in lines]


def tcp_positions(states: np.ndarray) -> np.ndarray:
    """TCP positions (T, 3) of the scene's Franka for joint states ``(T, >= 7)``."""
    from assistron.assembly.system import tcp_position_fn
    from assistron.sim.robot import SIM_PANDA

    kin = SIM_PANDA.kinematics()
    fk = tcp_position_fn(kin, lambda: kin.model.qpos0)
    return np.stack([fk(np.asarray(s[:7], dtype=np.float64)) for s in states])


def wait_for(predicate, timeout: float, what: str, every: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def driven_ticks(out: Path, seed: int = 0) -> int:
    """Ticks logged so far in which the person's input reached the loop (``user_qd`` set)."""
    path = out / f"episode_seed{seed}.jsonl"
    if not path.exists():
        return 0
    lines = path.read_text().splitlines()
    n = 0
    for line in lines:
        try:
            n += json.loads(line)["user_qd"] is not None
        except (ValueError, KeyError):
            break  # a line being written
    return n


def logged_ticks(out: Path, seed: int = 0) -> int:
    path = out / f"episode_seed{seed}.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0
