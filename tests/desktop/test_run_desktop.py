"""``assistron run`` on a real X server, as a person starts it on a desktop: every device beside
the MuJoCo viewer, the offscreen cameras, the recording and Rerun (issue: the keyboard window
made the first camera frame crash with ``EGL_BAD_ACCESS``; :mod:`assistron.util.gl`).

Each run is a real process paced to 15 Hz: keys reach the pygame window through the X test
extension, the terminal device reads a pseudo-terminal, the gamepad is an SDL virtual pad
inside the process (``gamepad_run.py``). Input is held until the loop has logged enough ticks
that carried it (so a loaded machine only makes the run longer), then the run is ended the way
a person ends it, Ctrl-C. Each checks the exit status, that the policy ran (no failed plan), that
the arm moved as the input asked (TCP path from the recorded joint states), that the log and
the dataset are complete, and that the viewer drew the scene (a screenshot of the server).
"""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from assistron.recording import EpisodeReader
from desktop_helpers import (
    ASSISTRON,
    desktop_env,
    distinct_colours,
    driven_ticks,
    logged_ticks,
    read_log,
    screenshot,
    tcp_positions,
    wait_for,
    xdo,
)

SECONDS = 120.0  # an upper bound: every run here ends with Ctrl-C once it has what it needs
DRIVEN = 15  # ticks that must carry the person's input
START = 15  # ticks logged before the input starts (models warm, viewer up)


def _run_args(out: Path, *extra: str) -> list[str]:
    return [
        ASSISTRON,
        "run",
        "--no-voice",
        "--prompt",
        "open the drawer",
        "--seconds",
        str(SECONDS),
        "--out",
        str(out),
        *extra,
    ]


def _check_complete(out: Path, *, recorded: bool = True) -> list[dict]:
    """Every tick logged, no plan failed; the dataset holds the whole episode."""
    rows = read_log(out)
    failures = [e for r in rows for e in r["events"] if "policy failed" in e or "EGL" in e]
    assert not failures, failures[:3]
    assert any(
        "stopped by Ctrl-C" in e or "e-stop latched" in e for r in rows[-6:] for e in r["events"]
    ), "the run did not end with its Ctrl-C hold"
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
    assert len(driven) >= DRIVEN, "the input never reached the loop"
    tcp = tcp_positions(states[[driven[0], min(driven[-1] + 1, len(states) - 1)]])
    return tcp[1] - tcp[0]


def _viewer_drew(display: str) -> None:
    shot = screenshot(display)
    assert distinct_colours(shot) > 200, "the screen is blank: the MuJoCo viewer drew nothing"


def _until(out: Path, count, n: int, what: str, proc: subprocess.Popen) -> None:
    def done() -> bool:
        assert proc.poll() is None, f"assistron run exited early ({proc.returncode})"
        return count(out) >= n

    wait_for(done, 240, what)


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)  # how a person ends a run: the arm held, all saved


def test_keyboard_device_with_viewer_and_recording(xserver, tmp_path):
    """The issue's command: keyboard window, viewer on, recording on, the default method."""
    proc = subprocess.Popen(
        _run_args(tmp_path, "--device", "keyboard", "--viewer", "on"),
        env=desktop_env(xserver),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        window = xdo(xserver, "search", "--sync", "--classname", "assistron-keyboard")
        _until(tmp_path, logged_ticks, START, "the first ticks", proc)
        xdo(xserver, "windowfocus", "--sync", window.splitlines()[0])
        xdo(xserver, "keydown", "w")
        _until(tmp_path, driven_ticks, DRIVEN, "ticks driven by the 'w' key", proc)
        xdo(xserver, "keyup", "w")
        _viewer_drew(xserver)
        _stop(proc)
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
        env=desktop_env(xserver),
        stdin=slave,
        stdout=slave,
        stderr=slave,
        close_fds=True,
    )
    os.close(slave)
    chunks: list[bytes] = []
    threading.Thread(target=_drain, args=(master, chunks), daemon=True).start()
    try:
        _until(tmp_path, logged_ticks, START, "the first ticks", proc)
        deadline = time.monotonic() + 240
        while driven_ticks(tmp_path) < DRIVEN and time.monotonic() < deadline:
            os.write(master, b"w")  # a held key: the terminal repeats it at 30 Hz
            time.sleep(1 / 30)
        time.sleep(1.0)  # the key's hold time runs out: the person let go
        _viewer_drew(xserver)
        _stop(proc)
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
    args = _run_args(tmp_path, "--device", "gamepad", "--viewer", "on")[1:]
    out = subprocess.run(
        [sys.executable, str(driver), str(DRIVEN), *args],
        env=desktop_env(xserver),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    rows = _check_complete(tmp_path)
    rumbles = (tmp_path / "rumbles.txt").read_text().split()
    handovers = [
        i
        for i, r in enumerate(rows[1:], 1)
        if rows[i - 1]["mode"] == "auto" and r["mode"] == "assist" and r["i_ia"] and not r["i_user"]
    ]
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
        [
            ASSISTRON,
            "run",
            "--no-voice",
            "--seconds",
            "6",
            "--out",
            str(tmp_path),
            "--device",
            "keyboard",
            "--viewer",
            "off",
            "--no-record",
            "--rerun",
            "--save-rrd",
        ],
        env=desktop_env(xserver),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    rows = read_log(tmp_path)
    assert len(rows) >= 90
    assert not [e for r in rows for e in r["events"] if "policy failed" in e or "EGL" in e]
    # the policy planned from rendered frames (how often depends on the machine's load; the
    # policy is warmed up before the clock starts, so even a loaded machine gets chunks) and
    # the arm executed them
    assert sum(r["replanned"] for r in rows) >= 1
    assert max(max(abs(x) for x in r["executed"][:7]) for r in rows) > 0
    assert (tmp_path / "episode_seed0.rrd").stat().st_size > 10_000
    assert time.monotonic() - started < 120  # no wait on a viewer that never came up
