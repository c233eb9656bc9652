"""Faults injected into the real loop on the simulated table: does the arm stop, within the
limits, with a readable log, and does the process live?

Every scenario runs the system ``assistron run`` builds
(:func:`assistron.assembly.system.build_system`
with the shipped embedded policy and interaction detector, DLS IK, the cell's safety box,
1 torch thread) with a scripted gamepad (``PersonInput(ScriptedTeleop(frames))``), logging each
tick with ``assistron run``'s own JSON-lines writer. Where timing matters (a stalled policy, a
remote server) the loop is paced by :class:`assistron.assembly.realtime.RealtimeRunner` on the real
clock; elsewhere it is stepped as fast as it goes (same loop, same ticks). A fault is injected into
the real part: the policy's or detector's output (a wrapper around the shipped model), the scripted
pad, the microphone/recorder, ``assistron serve`` in a subprocess (SIGKILL, SIGSTOP), the MuJoCo
state (``env.data.qvel``/``qpos``), the disk (a real tmpfs of a few hundred kB in a private
mount namespace, where root and ``unshare`` allow it; else a file that fails with ENOSPC), and
the ``assistron run`` process itself (SIGKILL, SIGTERM).

Per fault: the *onset* is the first control period in which the faulty part failed to deliver a
good command (or the state went bad); from there: the largest joint speed commanded until the
arm is still, the periods until the command is zero, the periods until the arm is still
(command 0 and measured arm ``|qvel|`` below ``--still-qvel``), whether the e-stop latched, the
messages the person sees (the loop's events, the log lines), whether the JSONL is complete and
strict JSON, whether the process stayed alive; and, over the whole scenario, every executed
command against :class:`~assistron.control.safety.SafetyConfig` (velocity, acceleration outside a
stop, joint range). Scenarios run in worker processes; one that kills its worker is recorded as a
crash and the rest go on in a fresh worker.

The table is :data:`SCENARIOS`, one :class:`fault_scenarios.Scenario` (name, what is injected,
the run) per fault. The parts ``tests/app/test_faults.py`` shares (the plant trace, the
injectors, the system through :func:`assistron.app.run.system_config_of`) are in
:mod:`assistron.testing.faults`; the scripted person in ``benchmarks/fault_scenarios.py``; the
measurements and the stepped or paced session in ``benchmarks/fault_measure.py``; the scenarios,
their table and the orchestration here.

    nice -n 10 .venv/bin/python benchmarks/faults.py [--only NAME ...] [--list]
"""

from __future__ import annotations

import argparse
import errno
import io
import json
import math
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from assistron.testing.faults import (
    PROMPT,
    BrokenRecorder,
    FaultyDetector,
    FaultyPolicy,
    PlantTrace,
    make_system,
)
from assistron.util.files import atomic_write_text
from fault_measure import (
    Capture,
    Session,
    capture_log,
    check_jsonl,
    generic_message,
    measure,
    result,
    summarize_messages,
    top_counts,
    warm_up,
)
from fault_scenarios import Scenario, by_name, idle, pad, push

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "faults.json"
STILL_QVEL = 0.05  # rad/s: "still" = executed command 0 and measured |qvel| of the arm below this
TRACE_ENV = "ASSISTRON_FAULTS_TRACE"
ROOM_ENV = "ASSISTRON_FAULTS_DISK_ROOM"


# ----------------------------------------------------------------------------- the person


def child_frames() -> list:
    """The pad of the ``assistron run`` subprocesses: wait, drive forward, wait, drive back."""
    return idle(30) + push(45) + idle(30) + push(45, -0.8)


# ----------------------------------------------------------------------------- scenarios


def _policy(kind: str, ticks: int = 15, stall_s: float = 0.5, paced: bool = False):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        capture = capture_log()
        system = make_system(idle(200))
        loop = system.loop
        fault = FaultyPolicy(loop.policy, loop, kind, ticks=ticks, stall_s=stall_s)
        loop.policy = fault
        if paced:
            warm_up(loop)
        sess = Session(system, tmp / "episode.jsonl", paced=paced)
        sess.run_until(60 + (round(stall_s * 15) if kind == "stall" else 0))
        onset = fault.onset
        if kind == "stall" and onset is not None:
            onset += 1  # the late tick delivered (late); the robot side coasts from the next
        what = "once" if kind == "stall" else f"every call for {ticks} ticks, then healthy"
        out = result(sess, onset, capture, still, injected=f"from plan call {fault.at}: {what}")
        sess.close()
        return out

    return scenario


def _detector(kind: str):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        capture = capture_log()
        system = make_system(idle(200), log_p_it=True)  # evaluated every tick (--log-p-it)
        loop = system.loop
        fault = FaultyDetector(loop.detector, loop, kind)
        loop.detector = fault
        sess = Session(system, tmp / "episode.jsonl")
        sess.run_until(45)
        after = sess.records[fault.onset or 0 :]
        out = result(
            sess,
            fault.onset,
            capture,
            still,
            handovers_after_fault=sum(r.i_ia for r in after),
            stop_expected=False,
            design="a failing detector means no automatic handover: the VLA keeps "
            "AUTO, the person can still take over with the stick",
        )
        sess.close()
        return out

    return scenario


def gamepad_disconnect(tmp: Path, still: float) -> dict[str, Any]:
    capture = capture_log()
    frames = idle(20) + push(20)  # the person drives (ASSIST) when the pad goes
    system = make_system(frames, on_end="disconnect")
    sess = Session(system, tmp / "episode.jsonl")
    sess.run_until(60)
    onset = next(
        (i for i, r in enumerate(sess.records) if any("e-stop latched" in e for e in r.events)),
        None,
    )
    out = result(
        sess,
        onset,
        capture,
        still,
        mode_before_fault=None if not onset else sess.records[onset - 1].mode.value,
    )
    sess.close()
    return out


def _voice_at_start(case: str):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        from assistron.app import run
        from assistron.voice import capture as voice_capture

        capture = capture_log()
        model: Path | None = None
        real_find = voice_capture.find_input_device
        if case != "no_microphone":  # a microphone is there, the ASR model is not usable
            voice_capture.find_input_device = lambda device=None: {
                "name": "fake mic",
                "max_input_channels": 1,
            }
            model = tmp / "whisper"
            if case == "asr_model_corrupt":
                from assistron.voice.models import REQUIRED_FILES

                model.mkdir()
                for f in REQUIRED_FILES:
                    (model / f).write_bytes(b"\x00garbage")
        args = argparse.Namespace(
            no_voice=False, method="assistron", asr_model=model, prompt=PROMPT
        )
        crash, voice, recorder = None, None, None
        try:
            voice, recorder = run._voice(args)
        except Exception:
            crash = traceback.format_exc(limit=3)
        finally:
            voice_capture.find_input_device = real_find
        out: dict[str, Any] = {
            "alive": crash is None,
            "exception_at_start": crash,
            "host_has_input_device": _has_input_device(real_find),
            "voice_enabled": voice is not None,
            "messages": summarize_messages([], capture.lines, None),
            "stop_expected": False,
            "design": "no motion fault: the run goes on with the typed --prompt",
        }
        if crash is None:  # the run goes on: the loop on the typed prompt
            system = make_system(idle(60), voice=voice, recorder=recorder)
            sess = Session(system, tmp / "episode.jsonl")
            sess.run_until(30)
            run_out = result(sess, None, capture, still)
            out.update({k: run_out[k] for k in ("limits", "log", "periods")})
            out["alive"] = sess.crash is None
            sess.close()
        return out

    return scenario


def _has_input_device(find: Callable) -> bool:
    try:
        find()
        return True
    except Exception:
        return False


def microphone_fails_mid_run(tmp: Path, still: float) -> dict[str, Any]:
    """The real recorder with no input device: pressing talk raises in ``update``."""
    from assistron.voice.asr import Transcriber
    from assistron.voice.capture import PushToTalkRecorder
    from assistron.voice.pipeline import VoicePipeline

    capture = capture_log()
    voice = VoicePipeline(Transcriber("tiny.en", cpu_threads=1))
    frames = idle(15) + push(10) + [pad(left=(0.0, 0.8), pressed=("x",))] * 5 + idle(10)
    frames += [pad(pressed=("start",)), *push(20)]  # release talk, press reset, drive again
    system = make_system(frames, voice=voice, recorder=PushToTalkRecorder())
    return _recorder_run(system, capture, tmp, still, 70)


def recorder_raises_every_call(tmp: Path, still: float) -> dict[str, Any]:
    capture = capture_log()
    frames = [*idle(15), *push(10), *idle(10), pad(pressed=("start",)), *push(20)]
    system = make_system(frames, recorder=BrokenRecorder(at=20))
    return _recorder_run(system, capture, tmp, still, 70)


def _recorder_run(system: Any, capture: Capture, tmp: Path, still: float, n: int) -> dict:
    sess = Session(system, tmp / "episode.jsonl")
    sess.run_until(n)
    recs = sess.records
    onset = next(
        (i for i, r in enumerate(recs) if any("user input failed" in e for e in r.events)), None
    )
    reset = next((i for i, r in enumerate(recs) if any("cleared" in e for e in r.events)), None)
    moved_after_reset = None
    if reset is not None:
        moved_after_reset = any(max(map(abs, r.executed[:7])) > 0 for r in recs[reset + 1 :])
    out = result(
        sess,
        onset,
        capture,
        still,
        reset_pressed=True,
        reset_reached_loop=reset is not None,
        reset_at_period=reset,
        moves_again_after_reset=moved_after_reset,
        relatched_after_reset=reset is not None
        and any("e-stop latched" in e for r in recs[reset:] for e in r.events),
    )
    sess.close()
    return out


def _remote(kind: str):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        from assistron.policies.remote.client import healthy, wait_healthy

        capture = capture_log()
        port = free_port()
        server = spawn_server(port, tmp / "serve1.log")
        servers = [server]
        try:
            wait_healthy(port, timeout_s=180.0, proc=server)
            frames = [*idle(30), *push(20), *idle(20), *push(20, -0.8)]  # AUTO and ASSIST
            system = make_system(frames, on_end="loop", policy=f"ws://127.0.0.1:{port}")
            loop = system.loop
            warm_up(loop)
            sess = Session(system, tmp / "episode.jsonl", paced=True)

            def moving() -> bool:
                return (
                    len(sess.records) >= 20 and max(map(abs, sess.records[-1].executed[:7])) > 0.2
                )

            sess.run_until(90, stop=moving)
            fault_at = len(sess.records)
            os.kill(server.pid, signal.SIGKILL if kind == "kill" else signal.SIGSTOP)
            t_fault = time.monotonic()
            sess.run_until(fault_at + 60)
            onset = next(
                (
                    i
                    for i in range(fault_at, len(sess.records))
                    if any("policy server" in e for e in sess.records[i].events)
                ),
                None,
            )
            if kind == "kill":  # restarted while the loop goes on (it keeps retrying)
                server = spawn_server(port, tmp / "serve2.log")
                servers.append(server)
                deadline = time.monotonic() + 180
                while (
                    not healthy(port, timeout_s=0.2)
                    and time.monotonic() < deadline
                    and not sess.crash
                ):
                    sess.run_until(len(sess.records) + 15)
            else:
                os.kill(server.pid, signal.SIGCONT)
            back = len(sess.records)
            sess.run_until(
                back + 150, stop=lambda: max(map(abs, sess.records[-1].executed[:7])) > 0
            )
            moved = next(
                (
                    i
                    for i in range(back, len(sess.records))
                    if max(map(abs, sess.records[i].executed[:7])) > 0
                ),
                None,
            )
            out = result(
                sess,
                onset,
                capture,
                still,
                fault_injected_at_period=fault_at,
                periods_from_fault_to_onset=None if onset is None else onset - fault_at,
                wall_s_fault_to_restart=time.monotonic() - t_fault,
                server_back_at_period=back,
                periods_from_server_back_to_motion=None if moved is None else moved - back,
                note="the chunk planned before the fault goes on executing until the "
                "loop needs a new one (AUTO re-plans every 8 ticks)",
            )
            sess.close()
            return out
        finally:
            for s in servers:
                if s.poll() is None:
                    os.kill(s.pid, signal.SIGCONT)
                    s.kill()
                s.wait(30)

    return scenario


def _sim_nan(field: str):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        capture = capture_log()
        system = make_system(idle(200))
        sess = Session(system, tmp / "episode.jsonl")
        sess.run_until(17)
        onset = len(sess.records)  # the next tick steps the corrupted state
        env = system.env.unwrapped
        arr = env.data.qvel if field == "qvel" else env.data.qpos
        adr = env._arm_vadr if field == "qvel" else env._arm_qadr
        arr[adr] = np.nan
        sess.run_until(60)
        after = {
            "obs_joint_position_finite": bool(
                np.all(np.isfinite(np.asarray(system.loop.obs["joint_position"])))
            ),
            "arm_qvel_finite_at_end": bool(np.all(np.isfinite(env.data.qvel[env._arm_vadr]))),
            "arm_qpos_finite_at_end": bool(np.all(np.isfinite(env.data.qpos[env._arm_qadr]))),
        }
        out = result(
            sess,
            onset,
            capture,
            still,
            state_after=after,
            injected=f"env.data.{field}[arm] = NaN between ticks {onset - 1} and {onset}",
        )
        sess.close()
        return out

    return scenario


# ------------------------------------------------------- `assistron run` in a subprocess


def child_cmd(out: Path, extra: list[str]) -> list[str]:
    """``assistron run`` (Assistron, shipped models, no microphone) with the scripted pad."""
    return [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child-run",
        "--method",
        "assistron",
        "--no-voice",
        "--viewer",
        "off",
        "--threads",
        "1",
        "--out",
        str(out),
        *extra,
    ]


def run_child(
    out: Path, extra: list[str], trace: Path | None, env_extra: dict | None = None
) -> subprocess.Popen:
    env = dict(os.environ, **(env_extra or {}))
    if trace is not None:
        env[TRACE_ENV] = str(trace)
    return subprocess.Popen(
        child_cmd(out, extra), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def child_result(
    proc: subprocess.Popen,
    err: str,
    trace_path: Path | None,
    checks: dict,
    onset_reason: str | None,
    still: float,
    **extra: Any,
) -> dict[str, Any]:
    from assistron.control.safety import SafetyConfig
    from assistron.sim import scene

    out: dict[str, Any] = {"exit_code": proc.returncode, **checks, **extra}
    cfg = SafetyConfig(workspace_lower=scene.WORKSPACE_LOWER, workspace_upper=scene.WORKSPACE_UPPER)
    lines = [(0.0, x) for x in err.splitlines() if x.startswith("assistron")]
    out["stderr_tail"] = [x for x in err.splitlines()[-4:]]
    tb = "Traceback (most recent call last)" in err
    out["traceback_on_stderr"] = tb
    if trace_path is not None and trace_path.exists():
        t = json.loads(trace_path.read_text())
        onset = None
        if onset_reason is not None:
            onset = next((i for i, r in enumerate(t["reasons"]) if onset_reason in r), None)
        q_range = (t["q_low"], t["q_high"])
        out.update(measure(np.array(t["executed"]), t["qvel"], t["q"], onset, cfg, still, q_range))
        out["estop_latched"] = bool(t["estopped"])
        out["periods_in_memory"] = len(t["executed"])
    out["messages"] = {
        "log_lines": top_counts({generic_message(x): 1 for _, x in lines[-12:]}, 12),
        "log_lines_total": len(lines),
    }
    return out


def _checks_cmd(out: Path, result_path: Path) -> list[str]:
    return [
        sys.executable,
        str(Path(__file__).resolve()),
        "--check-run",
        str(out),
        "--check-result",
        str(result_path),
    ]


def check_run_outputs(out: Path) -> dict[str, Any]:
    """The JSONL and the dataset an ``assistron run`` left in ``out`` (after it ended)."""
    from assistron.recording import EpisodeReader

    res: dict[str, Any] = {"log": check_jsonl(out / "episode_seed0.jsonl", None)}
    ds = out / "dataset"
    if ds.exists():
        try:
            r = EpisodeReader(ds)
            frames = [
                len(r.load_episode(i, keys=["action"])["action"]) for i in range(r.num_episodes)
            ]
            res["dataset"] = {"readable": True, "episodes": r.num_episodes, "frames": frames}
        except Exception as exc:
            res["dataset"] = {"readable": False, "error": f"{type(exc).__name__}: {exc}"}
        res["dataset"]["temp_files_left"] = len(list(ds.rglob("*.tmp-*")))
    if (out / "episode_seed0.jsonl").exists():
        res["log_last_executed_speed"] = _last_speed(out / "episode_seed0.jsonl")
    return res


def _last_speed(path: Path) -> float | None:
    lines = [x for x in path.read_text().splitlines() if x.endswith("}")]
    return max(map(abs, json.loads(lines[-1])["executed"][:7])) if lines else None


def _disk_full(record: bool):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        out_dir, trace = tmp / "full", tmp / "trace.json"
        checks_path = tmp / "checks.json"
        extra = ["--fast", "--seconds", "120"] + ([] if record else ["--no-record"])
        size = "400k" if record else "160k"
        real_fs = os.geteuid() == 0 and shutil.which("unshare") is not None
        if real_fs:  # a real small file system in a private mount namespace
            out_dir.mkdir()
            inner = " ".join(map(_q, child_cmd(out_dir / "out", extra)))
            script = (
                f"mount -t tmpfs -o size={size} tmpfs {_q(out_dir)} && {inner}; rc=$?; "
                f"{' '.join(map(_q, _checks_cmd(out_dir / 'out', checks_path)))}; exit $rc"
            )
            env = dict(os.environ, **{TRACE_ENV: str(trace)})
            proc = subprocess.Popen(
                ["unshare", "-m", "sh", "-c", script],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
        else:  # the log's file fails with ENOSPC after ``room`` bytes (as tests/app/test_run.py)
            proc = run_child(
                out_dir / "out", [*extra, "--no-record"], trace, env_extra={ROOM_ENV: "160000"}
            )
        _, err = proc.communicate(timeout=600)
        if real_fs:
            checks = json.loads(checks_path.read_text()) if checks_path.exists() else {}
        else:
            checks = check_run_outputs(out_dir / "out")
        return child_result(
            proc,
            err,
            trace,
            checks,
            "robot side holds (disk full)",
            still,
            filesystem=f"tmpfs {size} (unshare -m)"
            if real_fs
            else "injected ENOSPC after 160000 bytes of log",
            alive=proc.returncode in (0, 2) and "Traceback" not in err,
            stopped_cleanly=proc.returncode == 2,
        )

    return scenario


def _q(x: Any) -> str:
    import shlex

    return shlex.quote(str(x))


def _killed(sig: int):
    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        out_dir, trace = tmp / "out", tmp / "trace.json"
        proc = run_child(out_dir, ["--seconds", "120"], trace)  # paced, as a person's run
        log = out_dir / "episode_seed0.jsonl"
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and log.read_bytes().count(b"\n") >= 150:
                break
            time.sleep(0.05)
        sent = log.read_bytes().count(b"\n") if log.exists() else 0
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=300)
        checks = check_run_outputs(out_dir)
        if sig == signal.SIGKILL and (out_dir / "dataset").exists():  # a later run reopens it
            from assistron import recording

            w = recording.EpisodeWriter(out_dir / "dataset", fps=15)
            w.close()
            checks["dataset_after_reopen"] = check_run_outputs(out_dir).get("dataset")
        onset = "robot side holds (run stopped by a signal)" if sig == signal.SIGTERM else None
        res = child_result(
            proc,
            err,
            trace,
            checks,
            onset,
            still,
            log_lines_when_signalled=sent,
            alive=False,
            killed_by_design=True,
        )
        if sig == signal.SIGKILL:
            res["note"] = (
                "the simulated robot dies with the process; a real robot's own "
                "watchdog stops it after watchdog_periods (2) of its last command"
            )
        return res

    return scenario


def child_run(argv: list[str]) -> int:
    """``assistron run`` with the scripted pad (as tests do); a trace of the robot for the
    parent where ``$ASSISTRON_FAULTS_TRACE`` says."""
    import torch

    import assistron.assembly.system
    from assistron.app import cli, run
    from assistron.teleop.devices import ScriptedTeleop

    torch.set_num_threads(1)
    frames = child_frames()
    run._device = lambda a: ScriptedTeleop(frames, on_end="loop")
    trace_path, built = os.environ.get(TRACE_ENV), []
    real = assistron.assembly.system.build_system

    def build(*a: Any, **kw: Any) -> Any:
        s = real(*a, **kw)
        built.append((s, PlantTrace(s.env)))
        return s

    assistron.assembly.system.build_system = build
    room = os.environ.get(ROOM_ENV)
    if room:
        _log_fails_after(int(room))
    try:
        code = cli.main(["run", *argv])
    finally:
        if trace_path and built:
            s, tr = built[0]
            recs = s.loop.records
            Path(trace_path).write_text(
                json.dumps(
                    {
                        "executed": [r.executed for r in recs],
                        "reasons": [r.reason for r in recs],
                        "qvel": tr.qvel,
                        "q": tr.q,
                        "estopped": s.loop.safety.estopped,
                        "q_low": s.env.unwrapped.q_low.tolist(),
                        "q_high": s.env.unwrapped.q_high.tolist(),
                    }
                )
            )
    return code


def _log_fails_after(room: int) -> None:
    class Full(io.RawIOBase):
        def __init__(self, path: Any) -> None:
            self.fh, self.room = open(path, "wb", buffering=0), room

        def writable(self) -> bool:
            return True

        def write(self, b: Any) -> int:
            if self.room <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            n = self.fh.write(bytes(b[: self.room]))
            self.room -= n
            return n

    real_open = pathlib.Path.open

    def opener(self: Path, mode: str = "r", *a: Any, **kw: Any) -> Any:
        if self.suffix == ".jsonl" and mode == "w":
            return io.TextIOWrapper(io.BufferedWriter(Full(self)))
        return real_open(self, mode, *a, **kw)

    pathlib.Path.open = opener  # type: ignore[method-assign]


# ----------------------------------------------------------------------------- servers


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn_server(port: int, log: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "assistron.app.cli",
        "serve",
        "--policy",
        "embedded",
        "--port",
        str(port),
        "--threads",
        "1",
    ]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log.open("w"))


# ----------------------------------------------------------------------------- a real arm


def _videos(tmp: Path) -> dict[str, Path]:
    """Camera videos as ``assistron run`` records them (2 s of the simulated table)."""
    out = tmp / "recorded"
    cmd = [
        sys.executable,
        "-m",
        "assistron.app.cli",
        "run",
        "--method",
        "direct",
        "--device",
        "scripted",
        "--no-voice",
        "--seconds",
        "2",
        "--fast",
        "--viewer",
        "off",
        "--out",
        str(out),
    ]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    return {
        v: next((out / "dataset" / "videos").glob(f"observation.images.{v}/*/*.mp4"))
        for v in ("exterior", "wrist")
    }


def _cameras(videos: dict[str, Path], wrist_frames: int | None = None) -> list[str]:
    stop = "" if wrist_frames is None else f"?frames={wrist_frames}"
    return [f"exterior=file:{videos['exterior']}", f"wrist=file:{videos['wrist']}{stop}"]


def make_franka_system(frames: list, cameras: list[str]) -> Any:
    """:func:`make_system` on franky-sim (``--robot franka:127.0.0.1``) with file cameras."""
    return make_system(frames, on_end="hold", robot="franka:127.0.0.1", camera=tuple(cameras))


def _robot(kind: str):
    """Faults of a real arm on franky-sim, paced on the real clock: a reflex (collision) while
    the person drives, a camera that dies, the simulator killed (the link gone)."""

    def scenario(tmp: Path, still: float) -> dict[str, Any]:
        from assistron.robots.franky_sim import FrankySim

        videos = _videos(tmp)
        capture = capture_log()
        with FrankySim() as sim:
            wrist = 40 if kind == "stale_camera" else None  # frames until the camera dies
            system = make_franka_system(idle(15) + push(300), _cameras(videos, wrist))
            sess = Session(system, tmp / "episode.jsonl", paced=True)
            warm_up(sess.loop)
            inject = {"reflex": sim.inject_reflex, "disconnect": sim.kill}.get(kind)
            sess.run_until(40)
            if inject is not None:
                inject()
            sess.run_until(120)
            last = sess.loop.records[-1:]  # the tick that found the arm gone (logged by run)
            if last and (not sess.records or last[0] is not sess.records[-1]):
                sess.records += last
                sess.log.write(last[0])
                sess.log.flush()
            onset = _robot_onset(kind, sess.records)
            out = result(
                sess,
                onset,
                capture,
                still,
                robot="franky-sim FR3 (loopback)",
                stop_expected=kind != "disconnect",
            )
            if kind == "disconnect":
                lost = _robot_onset(kind, sess.records, "lost the")
                out["held_after_periods"] = None if onset is None else onset - 40
                out["detected_after_periods"] = None if lost is None else lost - 40
                out["stopped_cleanly"] = "RobotConnectionError" in (sess.crash or "")
                out["alive"] = out["stopped_cleanly"]  # the run ends with its message, by design
                out["note"] = (
                    "the simulator is gone, so the arm's motion after the fault cannot be "
                    "measured; held_after_periods: the kill (after period 40) to the loop "
                    "holding the arm on its frozen clock; detected_after_periods: to the lost "
                    "link (libfranka's 1 s UDP timeout)"
                )
            sess.close()
        return out

    return scenario


def robot_frozen_clock(tmp: Path, still: float) -> dict[str, Any]:
    """franky-sim SIGSTOPped for 0.5 s while the person drives (a controller, or the link to
    it, that stalls): franky hands the client its last state, so the arm's clock stands still.
    The loop must hold the arm within 2 ticks of the first tick on a stopped clock (onset), say
    why, and go on when the state flows again (SIGCONT before libfranka's 1 s timeout)."""
    import os
    import signal as sig

    from assistron.robots.franky_sim import FrankySim

    videos = _videos(tmp)
    capture = capture_log()
    with FrankySim() as sim:
        system = make_franka_system(idle(15) + push(300), _cameras(videos))
        sess = Session(system, tmp / "episode.jsonl", paced=True)
        warm_up(sess.loop)
        sess.run_until(40)
        os.kill(sim.pid, sig.SIGSTOP)
        sess.run_until(48)  # 8 ticks: 0.53 s
        os.kill(sim.pid, sig.SIGCONT)
        sess.run_until(120)
        clock = [r.robot_time for r in sess.records]
        onset = next((i for i in range(41, len(clock)) if clock[i] == clock[i - 1]), None)
        said = [i for i, r in enumerate(sess.records) if "arm state frozen" in r.reason]
        out = result(sess, onset, capture, still, robot="franky-sim FR3 (loopback), SIGSTOP")
        stuck = [i for i in range(1, len(clock)) if clock[i] == clock[i - 1]]
        moving = [i for i in stuck if max(abs(x) for x in sess.records[i].executed[:7]) > 0]
        out.update(
            {
                "ticks_on_a_stopped_clock": len(stuck),
                "held_and_said_at_period": said[0] if said else None,
                "said_after_onset_periods": None if not said or onset is None else said[0] - onset,
                "moving_commands_on_a_stopped_clock": len(moving),
                "moving_again_after": next(
                    (i for i in range(48, len(clock)) if i not in stuck and i not in said), None
                ),
            }
        )
        sess.close()
    return out


def _robot_onset(kind: str, records: list, text: str | None = None) -> int | None:
    """The first record that names the fault (a killed simulator: its frozen clock, which the
    loop reports before libfranka gives up on the link)."""
    text = (
        text
        or {
            "reflex": "reflex",
            "stale_camera": "holding: camera",
            "disconnect": "arm state frozen",
        }[kind]
    )
    for i, r in enumerate(records):
        if text in r.reason or any(text in e for e in r.events):
            return i
    return None


def robot_loop_sigkill(tmp: Path, still: float) -> dict[str, Any]:
    """``assistron run --robot franka:...`` SIGKILLed while the person drives, timed from the
    kill on franky-sim's own record of its arm (``FrankySim(trace=...)``): franky-sim freezes
    the arm when the TCP connection closes; a physical FR3 aborts the motion with its
    communication reflex instead (``docs/robots.md``)."""
    from assistron.robots.franky_sim import FrankySim, speed_between, still_after

    videos = _videos(tmp)
    script = tmp / "pad.json"
    atomic_write_text(
        script, json.dumps({"segments": [{"from": 0.5, "to": 600, "left": [0, 0.8]}]})
    )
    out_dir = tmp / "out"
    with FrankySim(trace=tmp / "arm.bin") as sim:
        cmd = [
            sys.executable,
            "-m",
            "assistron.app.cli",
            "run",
            "--robot",
            "franka:127.0.0.1",
            "--device",
            "scripted",
            "--script",
            str(script),
            "--no-voice",
            "--viewer",
            "off",
            "--out",
            str(out_dir),
            "--threads",
            "1",
            *[a for c in _cameras(videos) for a in ("--camera", c)],
        ]
        err = (tmp / "stderr.txt").open("w")  # a file: a full pipe would block the run
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, text=True)
        log = out_dir / "episode_seed0.jsonl"
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and log.read_bytes().count(b"\n") >= 60:
                break
            time.sleep(0.05)
        speed_before = _last_speed(log) if log.exists() else None
        killed = time.monotonic()
        proc.kill()
        proc.wait(timeout=30)
        time.sleep(2.0)
        arm = sim.trace()
    stop = still_after(arm, killed, still)
    return {
        "log": check_jsonl(log, None),
        "exit_code": proc.returncode,
        "speed_before_kill_rad_s": speed_before,
        "arm_speed_before_kill_rad_s": speed_between(arm, killed - 0.5, killed),
        "arm_still_after_kill_s_wall": None if stop is None else stop[0],
        "arm_still_after_kill_s_robot_clock": None if stop is None else stop[1],
        "arm_speed_0.5_to_2_s_after_kill_rad_s": speed_between(arm, killed + 0.5, killed + 2.0),
        "alive": False,
        "killed_by_design": True,
        "note": "timed from the kill on franky-sim's own record of its arm (no second client); "
        "'still' = every joint below --still-qvel from positions 20 ms apart",
    }


# ----------------------------------------------------------------------------- the table


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("policy_nan", "policy returns NaN chunks for 1 s, then good ones", _policy("nan")),
    Scenario("policy_inf", "policy returns Inf chunks for 1 s, then good ones", _policy("inf")),
    Scenario("policy_wrong_shape", "policy returns (3, 8) chunks for 1 s", _policy("shape")),
    Scenario("policy_raises", "policy.plan raises for 1 s, then recovers", _policy("raise")),
    Scenario(
        "policy_stalls_0.5s",
        "policy.plan sleeps 0.5 s (7.5 periods), paced",
        _policy("stall", stall_s=0.5, paced=True),
    ),
    Scenario(
        "policy_stalls_2s",
        "policy.plan sleeps 2 s (30 periods), paced",
        _policy("stall", stall_s=2.0, paced=True),
    ),
    Scenario("detector_raises", "detector raises on every call from the 12th", _detector("raise")),
    Scenario("detector_nan", "detector returns NaN on every call from the 12th", _detector("nan")),
    Scenario(
        "gamepad_disconnect_in_assist",
        "pad disconnects while the person drives (ASSIST)",
        gamepad_disconnect,
    ),
    Scenario(
        "voice_no_microphone_at_start",
        "no input audio device at start (run._voice)",
        _voice_at_start("no_microphone"),
    ),
    Scenario(
        "voice_asr_model_missing_at_start",
        "--asr-model folder missing, microphone present",
        _voice_at_start("asr_model_missing"),
    ),
    Scenario(
        "voice_asr_model_corrupt_at_start",
        "--asr-model folder with corrupt files",
        _voice_at_start("asr_model_corrupt"),
    ),
    Scenario(
        "microphone_fails_mid_run",
        "talk pressed, the microphone cannot open (real recorder); then reset",
        microphone_fails_mid_run,
    ),
    Scenario(
        "recorder_update_raises_every_call",
        "recorder.update raises from the 20th tick on; then reset",
        recorder_raises_every_call,
    ),
    Scenario(
        "remote_server_killed",
        "assistron serve SIGKILLed mid-episode (ws://), paced; restarted",
        _remote("kill"),
    ),
    Scenario(
        "remote_server_frozen",
        "assistron serve SIGSTOPped mid-episode (ws://), paced; resumed",
        _remote("freeze"),
    ),
    Scenario("sim_qvel_nan", "env.data.qvel[arm] = NaN between two ticks", _sim_nan("qvel")),
    Scenario("sim_qpos_nan", "env.data.qpos[arm] = NaN between two ticks", _sim_nan("qpos")),
    Scenario(
        "disk_full_log", "disk fills under the JSONL (assistron run --no-record)", _disk_full(False)
    ),
    Scenario(
        "disk_full_dataset", "disk fills under log + dataset (assistron run)", _disk_full(True)
    ),
    Scenario(
        "assistron_run_sigkill", "assistron run SIGKILLed mid-episode", _killed(signal.SIGKILL)
    ),
    Scenario(
        "assistron_run_sigterm", "assistron run SIGTERMed mid-episode", _killed(signal.SIGTERM)
    ),
    Scenario(
        "robot_reflex",
        "franky-sim FR3 reports a reflex while the person drives, paced",
        _robot("reflex"),
    ),
    Scenario(
        "robot_stale_camera",
        "the wrist camera (a file) dies after 40 frames, paced",
        _robot("stale_camera"),
    ),
    Scenario(
        "robot_disconnect",
        "franky-sim SIGKILLed mid-motion: the link is gone, paced",
        _robot("disconnect"),
    ),
    Scenario(
        "robot_frozen_clock",
        "franky-sim SIGSTOPped 0.5 s mid-motion: the arm's clock stands still, paced",
        robot_frozen_clock,
    ),
    Scenario(
        "robot_loop_sigkill",
        "assistron run --robot franka SIGKILLed while moving",
        robot_loop_sigkill,
    ),
)
"""The fault table, in the order it runs and prints."""
BY_NAME = by_name(SCENARIOS)


# ----------------------------------------------------------------------------- orchestration


def worker(names: list[str], results: Path, still: float) -> int:
    import torch

    torch.set_num_threads(1)
    for name in names:
        with results.open("a") as f:
            f.write(json.dumps({"event": "start", "name": name}) + "\n")
        t0, load = time.monotonic(), os.getloadavg()[0]
        with tempfile.TemporaryDirectory(prefix=f"fault-{name}-") as tmp:
            try:
                res = BY_NAME[name](Path(tmp), still)
            except Exception:
                res = {"alive": False, "harness_error": traceback.format_exc(limit=8)}
        res["wall_s"], res["load_1min_at_start"] = time.monotonic() - t0, load
        with results.open("a") as f:
            f.write(json.dumps({"event": "done", "name": name, "result": res}) + "\n")
    return 0


def orchestrate(names: list[str], still: float) -> dict[str, Any]:
    """Run the scenarios in worker processes; one that kills its worker is a crash, and the
    rest go on in a fresh worker."""
    out: dict[str, Any] = {}
    remaining = list(names)
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        path = Path(tmp) / "results.jsonl"
        while remaining:
            cmd = [
                sys.executable,
                str(Path(__file__).resolve()),
                "--worker",
                ",".join(remaining),
                "--results",
                str(path),
                "--still-qvel",
                str(still),
            ]
            proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            started = None
            for line in path.read_text().splitlines() if path.exists() else []:
                row = json.loads(line)
                if row["event"] == "start":
                    started = row["name"]
                    continue
                started = None
                if row["name"] not in out:
                    out[row["name"]] = row["result"]
                    print(f"  {row['name']}: {row['result']['wall_s']:.0f} s", flush=True)
            if started is not None and started not in out:  # it took the worker down
                out[started] = {
                    "alive": False,
                    "worker_crashed": True,
                    "worker_exit_code": proc.returncode,
                    "stderr_tail": proc.stderr.splitlines()[-6:],
                }
                print(f"  {started}: the worker died ({proc.returncode})", flush=True)
            elif proc.returncode != 0:  # died outside any scenario: record, do not loop
                for n in remaining:
                    out.setdefault(
                        n,
                        {
                            "alive": False,
                            "worker_exit_code": proc.returncode,
                            "stderr_tail": proc.stderr.splitlines()[-6:],
                        },
                    )
            remaining = [n for n in remaining if n not in out]
    return out


def verdict(name: str, r: dict[str, Any]) -> dict[str, Any]:
    """The targets: still within 2 periods, within the limits, a readable log, no crash."""
    lim = r.get("limits", {})
    log = r.get("log", {})
    judged = r.get("stop_expected", True) and "onset_period" in r

    def within(key: str) -> bool | None:
        return None if not judged else r.get(key) is not None and r[key] <= 2

    v = {
        "command_zero_within_2_periods": within("moving_command_periods_after_onset"),
        "arm_still_within_2_periods": within("periods_until_still"),
        "arm_below_0.1_rad_s_within_2_periods": within("periods_until_qvel_below_0.1"),
        "commands_within_limits": lim.get("within_limits"),
        "joints_within_model_range": lim.get("joints_within_model_range"),
        "log_readable": log.get("readable"),
        "no_crash": None if r.get("killed_by_design") else bool(r.get("alive")),
    }
    return v


def misses(results: dict[str, Any]) -> dict[str, list[str]]:
    """For each target, the scenarios that missed it (None = not judged there)."""
    keys = next(iter(results.values()))["verdict"].keys() if results else []
    return {k: [n for n, r in results.items() if r["verdict"].get(k) is False] for k in keys}


def table(results: dict[str, Any]) -> str:
    head = (
        f"{'fault':34} {'v_after':>7} {'zero':>4} {'still':>5} {'<0.1':>4} {'estop':>5} "
        f"{'limits':>6} "
        f"{'log':>4} {'alive':>5}  message"
    )
    rows = [head, "-" * len(head)]
    for name, r in results.items():
        msg = ""
        msgs = r.get("messages", {})
        for group in ("events", "log_lines"):
            if msgs.get(group):
                msg = msgs[group][0]["message"]
                break
        if r.get("stderr_tail") and ("exit_code" in r or not msg):
            msg = r["stderr_tail"][-1]

        def f(x: Any, fmt: str = "{}") -> str:
            return "-" if x is None else fmt.format(x)

        log = r.get("log", {})
        rows.append(
            f"{name:34} {f(r.get('max_speed_after_fault'), '{:.3f}'):>7} "
            f"{f(r.get('moving_command_periods_after_onset')):>4} "
            f"{f(r.get('periods_until_still')):>5} "
            f"{f(r.get('periods_until_qvel_below_0.1')):>4} "
            f"{f(r.get('estop_latched')):>5} {f(r.get('limits', {}).get('within_limits')):>6} "
            f"{f(log.get('readable')):>4} {f(r.get('alive')):>5}  {msg[:70]}"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="*", default=None, help="scenario names (default: all)")
    p.add_argument("--list", action="store_true")
    p.add_argument("--still-qvel", type=float, default=STILL_QVEL)
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--results", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--check-run", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--check-result", type=Path, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args.worker.split(","), args.results, args.still_qvel)
    if args.check_run:
        atomic_write_text(args.check_result, json.dumps(check_run_outputs(args.check_run)))
        return 0
    if args.list:
        for sc in SCENARIOS:
            print(f"{sc.name:36} {sc.description}")
        return 0
    from assistron.control.safety import SafetyConfig
    from assistron.util.machine import cpu_name

    names = args.only or list(BY_NAME)
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        p.error(f"unknown scenarios {unknown}; --list shows them")
    load0, t0 = os.getloadavg(), time.monotonic()
    results = orchestrate(names, args.still_qvel)
    results = {n: {"description": BY_NAME[n].description, **results[n]} for n in names}
    for n, r in results.items():
        r["verdict"] = verdict(n, r)
    cfg = SafetyConfig()
    doc = {
        "hardware": {
            "cpu": cpu_name(),
            "logical_cpus": os.cpu_count(),
            "load_average_at_start": load0,
            "load_average_at_end": os.getloadavg(),
            "nice": os.nice(0),
            "wall_s": time.monotonic() - t0,
        },
        "definitions": {
            "onset": "first control period in which the faulty part failed to deliver a good "
            "command (stall: the first robot-side period after the late tick)",
            "moving_command_periods_after_onset": "periods from the onset with a nonzero "
            "executed joint velocity before the first zero",
            "periods_until_still": f"periods from the onset until the end of the first one with "
            f"executed velocity 0 and measured arm |qvel| < "
            f"{args.still_qvel} rad/s",
            "limits": f"|qd_i| <= {np.round(cfg.vmax, 4).tolist()} rad/s; |dqd_i| <= amax_i*dt "
            f"(amax {list(cfg.amax)} rad/s^2) except on a stop (zero velocity, "
            "allowed to brake harder by design). Measured joints are checked against the "
            "simulated model's own ranges (joints_within_model_range) and, for information, "
            "against SafetyConfig's datasheet ranges: the kitchen_franka model's joint 6 is "
            "offset by -1.57 rad ([-1.657, 2.113] vs [-0.0175, 3.7525]) and its joint 4 upper "
            "limit is -0.4 (vs -0.0698)",
            "still_qvel_0.1": "periods_until_qvel_below_0.1: the same with 0.1 rad/s",
            "paced": "RealtimeRunner on the real clock: a late tick is followed by robot-side "
            "periods with the last command and no heartbeat; the simulated robot runs "
            "those periods after the late tick, with its (possibly new) command",
        },
        "targets": {
            "arm_still_within_periods": 2,
            "commands_within_limits": True,
            "log_readable": True,
            "crashes": 0,
        },
        "misses": misses(results),
        "results": results,
    }
    if args.only and args.out.exists():  # a subset re-measured: keep the others, say where
        old = json.loads(args.out.read_text())
        for r in results.values():
            r["hardware"] = doc["hardware"]
        doc = {**old, "results": {**old.get("results", {}), **results}}
        doc["misses"] = misses(doc["results"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(doc, indent=2, default=_jsonable))
    print(table(results))
    print(f"wrote {args.out}")
    return 0


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child-run":
        sys.exit(child_run(sys.argv[2:]))
    sys.exit(main())
