"""``assistron run`` on a real X server, as a person starts it on a desktop: every device beside
the MuJoCo viewer, the offscreen cameras, the recording and Rerun (issue: the keyboard window
made the first camera frame crash with ``EGL_BAD_ACCESS``; :mod:`assistron.gl`).

Each run is a real process: keys reach the pygame window through the X test extension, the
terminal device reads a pseudo-terminal, the gamepad is an SDL virtual pad inside the process
(``gamepad_run.py``). Each checks the exit status, that the policy ran (no failed plan), that
the arm moved as the input asked (TCP path from the recorded joint states), that the log and
the dataset are complete, and that the viewer drew the scene (a screenshot of the server).
"""

from __future__ import annotations

import os
import pty
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from assistron.sim.recording import EpisodeReader
from desktop_helpers import (
    ASSISTRON,
    desktop_env,
    distinct_colours,
    read_log,
    screenshot,
    tcp_positions,
    wait_for,
    xdo,
)

SECONDS = 8.0
TICKS = round(SECONDS * 15)


def _run_args(out: Path, *extra: str) -> list[str]:
    return [ASSISTRON, "run", "--no-voice", "--prompt", "open the drawer", "--seconds",
            str(SECONDS), "--out", str(out), *extra]  # fmt: skip


def _check_complete(out: Path, *, recorded: bool = True) -> list[dict]:
    """Every tick logged, no plan failed; the dataset holds the whole episode."""
    rows = read_log(out)
    assert len(rows) >= TICKS
    failures = [e for r in rows for e in r["events"] if "policy failed" in e or "EGL" in e]
    assert not failures, failures[:3]
    if recorded:
        ep = EpisodeReader(out / "dataset").load_episode(0)
        assert ep["action"].shape == (len(rows), 8)
        assert ep["observation.images.wrist"].shape == (len(rows), 224, 224, 3)
        assert ep["observation.images.wrist"].std() > 5  # real camera frames, not zeros
    return rows


def _displacement(out: Path, rows: list[dict]) -> np.ndarray:
    """TCP displacement (3,) in the base frame over the ticks the person commanded (from the
    recorded joint states)."""
    states = EpisodeReader(out / "dataset").load_episode(0)["observation.state"]
    driven = [i for i, r in enumerate(rows) if r["user_qd"] is not None]
    assert len(driven) >= 10, "the input never reached the loop"
    tcp = tcp_positions(states[[driven[0], min(driven[-1] + 1, len(states) - 1)]])
    return tcp[1] - tcp[0]


def _viewer_drew(display: str) -> None:
    shot = screenshot(display)
    assert distinct_colours(shot) > 200, "the screen is blank: the MuJoCo viewer drew nothing"


def test_keyboard_device_with_viewer_and_recording(xserver, tmp_path):
    """The issue's command: keyboard window, viewer on, recording on, the default method."""
    env = desktop_env(xserver)
    proc = subprocess.Popen(_run_args(tmp_path, "--device", "keyboard", "--viewer", "on"),
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)  # fmt: skip
    try:
        window = xdo(xserver, "search", "--sync", "--classname", "assistron-keyboard")
        wait_for(lambda: (tmp_path / "episode_seed0.jsonl").exists(), 120, "the first tick")
        xdo(xserver, "windowfocus", "--sync", window.splitlines()[0])
        time.sleep(0.5)
        xdo(xserver, "keydown", "w")
        time.sleep(2.0)
        xdo(xserver, "keyup", "w")
        _viewer_drew(xserver)
        output, _ = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, output[-3000:]
    rows = _check_complete(tmp_path)
    # forward ('w' = +x); in ASSIST the prior's own pull is fused in, so only +x is checked
    assert _displacement(tmp_path, rows)[0] > 0.02
    assert any(r["mode"] == "assist" and r["user_qd"] for r in rows)  # the person drove


def test_terminal_device_in_a_pty_with_viewer(xserver, tmp_path):
    """The terminal device reads a real pseudo-terminal (auto-repeated 'w' as a held key); the
    viewer on ``auto`` opens because a display exists."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        _run_args(tmp_path, "--device", "terminal", "--viewer", "auto", "--method", "direct"),
        env=desktop_env(xserver), stdin=slave, stdout=slave, stderr=slave, close_fds=True,
    )  # fmt: skip
    os.close(slave)
    chunks: list[bytes] = []
    reader = threading.Thread(target=_drain, args=(master, chunks), daemon=True)
    reader.start()
    try:
        wait_for(lambda: (tmp_path / "episode_seed0.jsonl").exists(), 120, "the first tick")
        time.sleep(0.5)
        for _ in range(60):  # 2 s of a key held down: the terminal repeats it at 30 Hz
            os.write(master, b"w")
            time.sleep(1 / 30)
        _viewer_drew(xserver)
        proc.wait(timeout=120)
    finally:
        proc.kill()
    output = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, output[-3000:]
    assert "terminal keys" in output  # the key map was shown
    rows = _check_complete(tmp_path)
    dx, dy, _ = _displacement(tmp_path, rows)  # Direct: the motion is the command, +x
    assert dx > 0.02 and abs(dy) < 0.5 * dx


def _drain(fd: int, into: list[bytes]) -> None:
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            return
        if not data:
            return
        into.append(data)


def test_gamepad_rumbles_when_the_detector_hands_over(xserver, tmp_path):
    """A gamepad (an SDL virtual pad in the run's process) beside the viewer and the cameras:
    the detector's handover makes it rumble once per handover (0.4 for 0.2 s); LB held after it
    lifts the hand (the person took the arm)."""
    driver = Path(__file__).with_name("gamepad_run.py")
    out = subprocess.run(
        [sys.executable, str(driver), *(_run_args(tmp_path, "--device", "gamepad",
                                                  "--viewer", "on")[1:])],
        env=desktop_env(xserver), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    rows = _check_complete(tmp_path)
    rumbles = [r for r in (tmp_path / "rumbles.txt").read_text().split()]
    handovers = [i for i, r in enumerate(rows[1:], 1)
                 if rows[i - 1]["mode"] == "auto" and r["mode"] == "assist" and r["i_ia"]
                 and not r["i_user"]]  # fmt: skip
    assert handovers, "the detector never handed control over in this run"
    # one buzz per handover (SDL also calls the motors with 0 when the 0.2 s are up)
    assert len([r for r in rumbles if r != "0"]) == len(handovers)
    assert rumbles[0] == str(round(0.4 * 0xFFFF))
    assert _displacement(tmp_path, rows)[2] > 0.02  # LB held after the handover: up (+z)


def test_headless_cameras_with_no_recording_and_rerun(xserver, tmp_path):
    """The second symptom of the issue: viewer off, no recording (cameras only for the models):
    every plan must still render. Rerun's native viewer cannot start on Xvfb's software GL: the
    run says so, keeps serving the stream, saves the .rrd and exits on time."""
    started = time.monotonic()
    out = subprocess.run(
        _run_args(tmp_path, "--device", "keyboard", "--viewer", "off", "--no-record", "--rerun",
                  "--save-rrd"),
        env=desktop_env(xserver), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows = _check_complete(tmp_path, recorded=False)
    assert sum(r["replanned"] for r in rows) >= 5  # the policy planned from rendered frames
    assert (tmp_path / "episode_seed0.rrd").stat().st_size > 10_000
    assert time.monotonic() - started < 90  # no wait on a viewer that never came up
    assert np.isfinite([x for r in rows for x in r["executed"]]).all()
