"""Faults through the real loop on the simulated table, with the shipped embedded policy and
interaction detector (the fast subset of ``benchmarks/faults.py``).

One system is built for the module (:func:`assistron.testing.faults.make_system`:
``build_system`` on the config ``assistron run`` builds; the plant trace and the injectors
are the benchmark's too, from :mod:`assistron.testing.faults`); each test
gives it a fresh scripted pad, injects one fault into a real part (the policy's or detector's
output, the pad, the microphone, the policy server, the MuJoCo state, the process) and checks
what reached the robot: the command is zero within 2 control periods of the fault (the
watchdog's 2 periods for a stall), the measured arm speed is below 0.1 rad/s two periods after
the command went to zero, every command is within the safety limits, and the loop lives on.
"""

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
import torch

from assistron.assembly.realtime import RealtimeRunner
from assistron.assembly.system import load_policy
from assistron.core.interfaces import Mode
from assistron.teleop.devices import ScriptedTeleop
from assistron.teleop.mapping import axes_from_controls
from assistron.teleop.person import PersonInput
from assistron.testing.faults import FaultyDetector, FaultyPolicy, PlantTrace, make_system
from run_helpers import pushing_run

IDLE = axes_from_controls()
PUSH = axes_from_controls(left=(0.0, 0.8))
STILL = 0.1  # rad/s, measured arm speed two periods after a zero command


@pytest.fixture(scope="module")
def system():
    torch.set_num_threads(1)
    s = make_system([])  # as assistron run builds it: no recording, sync
    s.plant = PlantTrace(s.env)
    s.base_policy, s.base_detector = s.loop.policy, s.loop.detector
    yield s
    s.close()


def fresh(system, frames, on_end="idle", voice=None, recorder=None, policy=None, detector=None):
    """The module's loop with a new pad and the given parts, reset on seed 0."""
    loop = system.loop
    loop.user = PersonInput(ScriptedTeleop(frames, on_end=on_end), voice, recorder)
    loop.policy = policy or system.base_policy
    loop.detector = detector or system.base_detector
    loop.config.detector_every_step = False
    loop.reset(seed=0)
    system.plant.clear()
    return loop


def speed(rec):
    return float(np.max(np.abs(rec.executed[:7])))


def assert_within_limits(records, loop):
    cfg = loop.config.safety
    ex = np.array([r.executed[:7] for r in records])
    assert np.all(np.abs(ex) <= cfg.vmax * (1 + 1e-9))
    prev = np.vstack([np.zeros((1, 7)), ex[:-1]])
    moving = np.abs(ex).max(axis=1) > 0  # a stop may brake harder, by design
    over = (np.abs(ex - prev) > cfg.amax * cfg.dt * (1 + 1e-9)).any(axis=1)
    assert not np.any(over & moving)


def assert_stops(records, qvel, onset, moving_periods=0):
    """Zero command ``moving_periods`` after the onset (<= 2), then braking below STILL."""
    assert moving_periods <= 2
    assert speed(records[onset - 1]) > 0.2  # it was moving when the fault came
    assert all(speed(r) > 0 for r in records[onset : onset + moving_periods])
    zero = onset + moving_periods
    assert speed(records[zero]) == 0 and speed(records[zero + 1]) == 0
    assert qvel[zero + 1] < STILL


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("nan", "NaN/Inf"),
        ("inf", "NaN/Inf"),
        ("shape", "shape (3, 8)"),
        ("raise", "policy failed (RuntimeError: CUDA error"),
    ],
)
def test_a_faulty_policy_holds_the_arm_at_once_and_the_loop_recovers(system, kind, message):
    loop = fresh(system, [IDLE] * 40)
    fault = loop.policy = FaultyPolicy(system.base_policy, loop, kind, ticks=5)
    recs = [loop.step() for _ in range(30)]
    onset = fault.onset
    assert onset is not None and any(message in e for e in recs[onset].events)
    assert_stops(recs, system.plant.qvel, onset)
    assert all(speed(r) == 0 for r in recs[onset : onset + 5])  # held while it is faulty
    assert any(speed(r) > 0 for r in recs[onset + 5 :])  # a good chunk moves it again
    assert_within_limits(recs, loop)


def test_a_stalled_policy_stops_the_arm_after_the_watchdogs_two_periods(system):
    class Clock:
        t = 0.0

        def __call__(self):
            return self.t

        def sleep(self, dt):
            self.t += dt

    clock = Clock()

    class Stalls(FaultyPolicy):
        def plan(self, request):
            self.calls += 1
            if self.calls == 3:
                self.onset = len(self.loop.records)
                clock.t += 0.5  # 7.5 control periods inside plan()
            return self.base.plan(request)

    loop = fresh(system, [IDLE] * 60)
    fault = loop.policy = Stalls(system.base_policy, loop, "stall")
    runner = RealtimeRunner(loop, clock=clock, sleep=clock.sleep)
    recs = []
    while len(recs) < 40:
        recs += runner.tick()
    onset = fault.onset + 1  # the first robot-side period without a fresh command
    assert "robot side" in recs[onset].reason and runner.stats.coasted == 6
    assert_stops(recs, system.plant.qvel, onset, moving_periods=2)
    assert any("stale command" in e for r in recs[onset:] for e in r.events)
    assert any(speed(r) > 0 for r in recs[onset + 6 :])  # re-planned, moving again
    assert_within_limits(recs, loop)


@pytest.mark.parametrize("kind", ["raise", "nan"])
def test_a_failing_detector_means_no_automatic_handover_and_the_loop_lives(system, kind):
    det = FaultyDetector(system.base_detector, system.loop, kind, at=1)
    loop = fresh(system, [IDLE] * 30, detector=det)
    loop.config.detector_every_step = True  # as --log-p-it: evaluated every tick
    recs = [loop.step() for _ in range(20)]
    assert det.calls == 20 and all(r.p_it is None and not r.i_ia for r in recs)
    assert all(r.mode is Mode.AUTO for r in recs)  # the VLA keeps control (by design)
    assert all(any("no automatic handover" in e for e in r.events) for r in recs)
    assert_within_limits(recs, loop)


def test_a_pad_that_disconnects_while_the_person_drives_latches_the_estop(system):
    loop = fresh(system, [IDLE] * 20 + [PUSH] * 20, on_end="disconnect")
    recs = [loop.step() for _ in range(50)]
    onset = 40
    assert recs[onset - 1].mode is Mode.ASSIST and recs[onset - 1].i_user
    assert any("arm stopped (e-stop latched)" in e for e in recs[onset].events)
    assert_stops(recs, system.plant.qvel, onset)
    assert all(r.mode is Mode.STOP and speed(r) == 0 for r in recs[onset:])
    assert loop.safety.estopped
    assert_within_limits(recs, loop)


def test_a_microphone_that_fails_mid_run_stops_the_arm_until_the_person_resets(system):
    from assistron.voice.asr import Transcriber
    from assistron.voice.capture import PushToTalkRecorder
    from assistron.voice.pipeline import VoicePipeline

    def unplugged(**kw):
        raise OSError("PortAudio: device unavailable")

    voice = VoicePipeline(Transcriber("tiny.en", cpu_threads=1))
    talk = axes_from_controls(left=(0.0, 0.8), pressed=("x",))
    frames = [IDLE] * 15 + [PUSH] * 10 + [talk] * 3 + [IDLE] * 6
    frames += [axes_from_controls(pressed=("start",))] + [PUSH] * 10
    recorder = PushToTalkRecorder(stream_factory=unplugged)
    loop = fresh(system, frames, voice=voice, recorder=recorder)
    recs = [loop.step() for _ in range(len(frames))]
    onset = 25
    assert any("user input failed: cannot open input audio device" in e for e in recs[onset].events)
    assert_stops(recs, system.plant.qvel, onset)
    assert all(speed(r) == 0 for r in recs[onset:34])  # latched until the reset
    assert any("e-stop cleared by the person" in e for e in recs[34].events)
    assert any(speed(r) > 0 for r in recs[35:])  # the person drives again
    assert_within_limits(recs, loop)


def test_a_policy_server_that_goes_away_holds_the_arm_and_is_used_again_when_back(system):
    from assistron.policies.remote.client import RemotePolicy
    from assistron.serving.server import PolicyServer, ServeConfig, ServerThread

    policy = load_policy(None)
    first = ServerThread(PolicyServer(policy, ServeConfig(port=0), spec="embedded")).start()
    port = first.port
    remote = RemotePolicy(f"ws://127.0.0.1:{port}", timeout_s=5.0)
    loop = fresh(system, [IDLE] * 200, policy=remote)
    try:
        recs = [loop.step() for _ in range(12)]  # AUTO, moving
        first.stop()  # the server goes away mid-episode (closes every connection)
        recs += [loop.step() for _ in range(12)]
        onset = next(i for i, r in enumerate(recs) if any("policy server" in e for e in r.events))
        assert 12 <= onset <= 16  # when the loop needs its next chunk
        assert_stops(recs, system.plant.qvel, onset)
        assert all(speed(r) == 0 for r in recs[onset:])
        srv = PolicyServer(policy, ServeConfig(port=port), spec="embedded")
        with ServerThread(srv):
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and speed(recs[-1]) == 0:
                recs.append(loop.step())
                time.sleep(0.05)  # the client backs off up to 2 s between reconnects
        assert speed(recs[-1]) > 0  # served again: it moves again
        assert_within_limits(recs, loop)
    finally:
        remote.close()


def test_a_nan_velocity_in_the_simulation_ends_the_episode_and_the_loop_lives(system):
    loop = fresh(system, [IDLE] * 40)
    recs = [loop.step() for _ in range(17)]
    env = system.env.unwrapped
    env.data.qvel[env._arm_vadr] = np.nan
    recs.append(loop.step())  # the physics notices the bad state
    assert loop.done and loop.info["termination_reason"] == "physics_nan"
    assert any("episode ended: physics_nan" in e for e in recs[-1].events)
    assert np.all(np.isfinite(np.asarray(loop.obs["joint_position"])))
    assert_within_limits(recs, loop)


def test_a_sigkilled_run_leaves_a_readable_log_and_a_dataset_that_reopens(tmp_path):
    from assistron.recording import EpisodeReader, EpisodeWriter

    cmd = pushing_run(tmp_path, push=0.8)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = tmp_path / "episode_seed0.jsonl"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and log.read_bytes().count(b"\n") >= 30:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = log.read_bytes().split(b"\n")  # the last piece: "" or a line cut by the kill
    rows = [json.loads(x) for x in lines[:-1]]  # every tick flushed before the kill
    assert len(rows) >= 30 and [r["t"] for r in rows] == sorted(r["t"] for r in rows)
    EpisodeWriter(tmp_path / "dataset", fps=15).close()  # the next run reopens it
    assert not list((tmp_path / "dataset").rglob("*.tmp-*"))
    assert EpisodeReader(tmp_path / "dataset").num_episodes == 0  # that episode is lost
