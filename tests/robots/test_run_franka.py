"""``assistron run --robot franka:127.0.0.1`` end to end: the real stack (embedded policy,
detector, IK, safety, loop, recorder) drives franky-sim through franky-control, with
file-backed cameras (videos ``assistron run`` recorded) and a scripted gamepad. Each run is a
real process paced to 15 Hz against a simulator that runs on its own clock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from assistron.recording import EpisodeReader
from assistron.robots.franky_sim import speed_between, still_after
from robots.helpers import HOST, franka_run


def _script(path: Path, *segments: dict, after: str = "idle") -> Path:
    path.write_text(json.dumps({"hz": 15, "segments": list(segments), "after": after}))
    return path


def _run(out: Path, videos, script: Path, seconds: float, *extra: str) -> subprocess.Popen:
    cmd = franka_run(out, videos, script, seconds, *extra)
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _rows(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "episode_seed0.jsonl").read_text().splitlines()]


def _wait_ticks(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    path = out / "episode_seed0.jsonl"
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read()[-3000:]  # type: ignore[union-attr]
        if path.exists() and len(path.read_text().splitlines()) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} ticks within {timeout} s")


def _states(out: Path) -> np.ndarray:
    return EpisodeReader(out / "dataset").load_episode(0)["observation.state"][:, :7]


def test_the_stack_drives_the_arm_guidance_acts_and_the_estop_latches(
    franky_sim, recorded_videos, tmp_path
):
    script = _script(
        tmp_path / "pad.json",
        {"from": 1.0, "to": 3.0, "left": [0, 1]},  # forward: ASSIST, guided
        {"from": 4.0, "to": 4.3, "pressed": ["back"]},  # the e-stop
        {"from": 4.3, "to": 6.0, "left": [0, 1]},  # pushing while latched: nothing moves
        {"from": 6.5, "to": 6.8, "pressed": ["start"]},  # reset
        {"from": 7.0, "to": 8.0, "left": [0, 1]},  # moves again
    )
    out = tmp_path / "run"
    proc = _run(out, recorded_videos, script, 9.0)
    output, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, output[-3000:]
    rows, q = _rows(out), _states(out)
    assert len(rows) == 135 == len(q)  # every tick logged and recorded
    assert not [e for r in rows for e in r["events"] if "failed" in e], output[-2000:]
    executed = np.array([r["executed"][:7] for r in rows])
    # (windows by tick: the script gives one frame per tick; a late tick moves the clock on)
    # the arm follows the executed commands: measured motion over the first push vs commanded
    push = np.arange(18, 42)  # 1.2 .. 2.8 s of the script
    moved = q[push[-1] + 1] - q[push[0]]
    clock = np.array([r["robot_time"] for r in rows])  # the arm's own clock after each tick
    period = np.diff(clock, prepend=clock[0] - 1 / 15)  # (a simulator may run behind the wall)
    commanded = (executed[push] * period[push + 1, None]).sum(axis=0)
    assert np.linalg.norm(moved) > 0.05
    assert np.dot(moved, commanded) / (np.linalg.norm(moved) * np.linalg.norm(commanded)) > 0.95
    assert 0.8 < np.linalg.norm(moved) / np.linalg.norm(commanded) < 1.2
    # ASSIST guidance acts: the executed chunk is the prior fused with u, not u itself
    assist = [r for r in rows if r["mode"] == "assist" and r["user_qd"] is not None]
    assert len(assist) > 15 and any(r["replanned"] for r in assist)
    fused = [np.abs(np.subtract(r["executed"][:7], r["user_qd"])).max() > 1e-3 for r in assist]
    assert np.mean(fused) > 0.5
    # the e-stop: STOP and zero velocity until the reset, the arm still while pushed
    pressed = next(i for i, r in enumerate(rows) if any("e-stop latched" in e for e in r["events"]))
    reset = next(i for i, r in enumerate(rows) if any("e-stop cleared" in e for e in r["events"]))
    assert pressed == 60 and reset == 98  # the script's BACK at 4.0 s, START at 6.5 s
    latched = np.arange(pressed, reset)
    assert all(rows[i]["mode"] == "stop" for i in latched)
    assert np.abs(executed[latched]).max() == 0.0
    settled = latched[8:]  # braking done within 0.5 s, then still although the stick pushes
    assert np.abs(q[settled[-1]] - q[settled[0]]).max() < 2e-3
    resumed = np.arange(108, 120)  # 7.2 .. 8.0 s: the stick again
    assert np.abs(q[resumed[-1]] - q[resumed[0]]).max() > 0.02


def test_a_sigkilled_loop_leaves_the_arm_still(traced, recorded_videos, tmp_path):
    """Timed from the kill on franky-sim's own record: franky-sim freezes the arm when the TCP
    connection closes (a physical FR3 aborts the motion with its communication reflex)."""
    script = _script(tmp_path / "pad.json", {"from": 0.5, "to": 60.0, "left": [0, 1]})
    proc = _run(
        tmp_path / "run", recorded_videos, script, 60.0, "--method", "direct", "--no-record"
    )
    _wait_ticks(tmp_path / "run", 40, proc)
    killed = time.monotonic()
    proc.send_signal(signal.SIGKILL)  # no handler, no hold
    proc.wait(timeout=10)
    time.sleep(1.0)
    arm = traced.trace()
    assert speed_between(arm, killed - 0.5, killed) > 0.05  # it was moving at the kill
    wall, _ = still_after(arm, killed)
    assert wall < 0.5
    assert speed_between(arm, killed + 0.5, time.monotonic()) < 0.01  # and it stays still


def test_a_simulator_killed_mid_run_is_a_clear_error_with_the_log_and_dataset_kept(
    franky_sim, recorded_videos, tmp_path
):
    script = _script(tmp_path / "pad.json", {"from": 0.5, "to": 60.0, "left": [0, 1]})
    out = tmp_path / "run"
    proc = _run(out, recorded_videos, script, 60.0, "--method", "direct")
    _wait_ticks(out, 30, proc)
    franky_sim.kill()
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, output[-3000:]  # a clear error, no traceback
    assert f"lost the connection to the Franka at {HOST}" in output
    assert "Traceback" not in output
    rows = _rows(out)  # every line a whole tick, the last one says what happened
    assert len(rows) >= 30 and any("lost the connection" in e for e in rows[-1]["events"])
    assert len(_states(out)) == len(rows)  # the dataset episode holds every logged tick


@pytest.mark.parametrize("fault", ["reflex", "stale camera"])
def test_a_reflex_latches_and_a_stale_camera_holds(fault, franky_sim, recorded_videos, tmp_path):
    """A reflex (collision) latches the e-stop until the person's reset recovers the arm; a
    camera that stops holds the arm without latching, saying why."""
    script = _script(
        tmp_path / "pad.json",
        {"from": 0.5, "to": 3.0, "left": [0, 1]},
        {"from": 3.5, "to": 3.8, "pressed": ["start"]},
        {"from": 4.0, "to": 5.0, "left": [0, 1]},
    )
    out = tmp_path / "run"
    extra = ["--method", "direct"]
    videos, seconds = dict(recorded_videos), 6.0
    if fault == "stale camera":  # the wrist camera dies after 8 s of frames, mid-run
        videos["wrist"], seconds = Path(f"{videos['wrist']}?frames=120"), 12.0
    proc = _run(out, videos, script, seconds, *extra)
    if fault == "reflex":
        _wait_ticks(out, 20, proc)
        franky_sim.inject_reflex()
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output[-3000:]
    rows = _rows(out)
    events = [e for r in rows for e in r["events"]]
    executed = np.array([r["executed"][:7] for r in rows])
    if fault == "reflex":
        first = next(i for i, r in enumerate(rows) if any("reflex" in e for e in r["events"]))
        assert any("e-stop latched" in e for e in rows[first]["events"])
        latched = [i for i in range(first + 1, len(rows)) if rows[i]["mode"] == "stop"]
        assert latched and np.abs(executed[latched]).max() == 0.0
        assert any("e-stop cleared" in e for e in events)  # START: recovered
        assert np.abs(executed[63:75]).max() > 0.05  # and driving again (4.2 .. 5.0 s: by tick)
    else:
        held = [i for i, r in enumerate(rows) if r["reason"].startswith("holding: camera wrist")]
        assert len(held) > 30 and "stopped or unplugged" in rows[held[0]]["reason"]
        assert held == list(range(held[0], len(rows)))  # from the camera's death to the end
        assert np.abs(executed[held]).max() == 0.0  # held, every tick after the camera died
        assert not any("e-stop latched" in e for e in events)  # not latched


def test_run_home_moves_the_arm_to_the_start_pose_first(recorded_videos, tmp_path):
    """``--home --yes``: before the first tick the arm goes to the policy's start pose (the
    arm's home for a rad/s policy, Direct here), from wherever franky-sim started it."""
    from assistron.core.action_space import DROID_START_POSE
    from assistron.core.robot_specs import FR3
    from assistron.robots.franky_sim import FrankySim

    script = _script(tmp_path / "pad.json", {"from": 0.0, "to": 0.1, "pressed": []})
    out = tmp_path / "run"
    with FrankySim(host=HOST, initial_q=DROID_START_POSE):
        proc = _run(out, recorded_videos, script, 1.0, "--method", "direct", "--home", "--yes")
        output, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, output[-3000:]
    first = _states(out)[0]
    np.testing.assert_allclose(first, FR3.home, atol=5e-3)
