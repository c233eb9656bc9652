"""``assistron run`` end to end, headless, with a scripted pad standing in for the person."""

import errno
import io
import json
import os
import pathlib
import signal
import subprocess
import time

import numpy as np
import pytest

from assistron.app import cli, run
from assistron.recording import EpisodeReader
from assistron.teleop.devices import ScriptedTeleop
from assistron.teleop.mapping import axes_from_controls
from run_helpers import pushing_run


def test_run_logs_every_tick_saves_the_episode_and_the_timeline(tmp_path, monkeypatch):
    frames = [axes_from_controls(left=(0.0, 1.0))] * 10 + [axes_from_controls(pressed=("a",))] * 5
    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(frames))
    code = cli.main(
        [
            "run",
            "--method",
            "direct",
            "--seconds",
            "2",
            "--fast",
            "--no-voice",
            "--viewer",
            "off",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    rows = [json.loads(x) for x in (tmp_path / "episode_seed0.jsonl").read_text().splitlines()]
    assert len(rows) == 30 and rows[0]["user_qd"] is not None
    assert rows[12]["executed"][7] == 1.0  # the A press closed the gripper
    reader = EpisodeReader(tmp_path / "dataset")
    ep = reader.load_episode(0)
    assert reader.num_episodes == 1 and ep["action"].shape == (30, 8)
    assert ep["observation.images.wrist"].shape == (30, 224, 224, 3)
    assert (tmp_path / "mode_timeline_seed0.png").stat().st_size > 5_000


def test_a_long_run_keeps_a_bounded_record_window_and_the_whole_log(tmp_path, monkeypatch):
    """The loop keeps only its latest records; every tick is in the log, the dataset and the
    timeline (read back from the log)."""
    from assistron.assembly import system
    from assistron.experiments import figures

    seen, systems = {}, []
    real_plot, real_build = figures.plot_mode_timeline, system.build_system
    monkeypatch.setattr(run, "RECORDS_KEPT", 4)
    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(PUSH, on_end="hold"))

    def plot(t, modes, prompts, **kw):
        seen["t"] = list(t)
        return real_plot(t, modes, prompts, **kw)

    def build(*a, **kw):
        systems.append(real_build(*a, **kw))
        return systems[-1]

    monkeypatch.setattr(figures, "plot_mode_timeline", plot)
    monkeypatch.setattr(system, "build_system", build)
    assert cli.main([*RUN, "--seconds", "6", "--out", str(tmp_path)]) == 0
    rows = [json.loads(x) for x in (tmp_path / "episode_seed0.jsonl").read_text().splitlines()]
    assert len(rows) == 90 and seen["t"] == [r["t"] for r in rows]
    loop = systems[0].loop
    assert loop.ticks == 90 and 4 <= len(loop.records) <= 8  # a window of the latest ticks
    assert loop.records[-1].t == rows[-1]["t"]
    ep = EpisodeReader(tmp_path / "dataset").load_episode(0)
    assert ep["action"].shape == (90, 8)  # the writer's columns grew past their first 64
    want = np.array([r["executed"] for r in rows], dtype=np.float32)
    np.testing.assert_array_equal(ep["action"], want)


def test_run_without_models_names_the_fix(tmp_path, monkeypatch, capsys):
    from assistron.assembly import system
    from assistron.policies.embedded import policy

    monkeypatch.setattr(policy, "DEFAULT_CHECKPOINT", tmp_path / "none.pt")
    monkeypatch.setattr(system, "_CACHE", {})  # not the policy an earlier test loaded
    code = cli.main(["run", "--method", "vla", "--no-voice", "--out", str(tmp_path)])
    assert code == 2  # a user error (exit 2, no traceback), naming the fix
    assert "assistron policy train" in capsys.readouterr().err


class _NearlyFullDisk(io.RawIOBase):
    """A file on a disk with ``room`` bytes left: the write that crosses it is short, then every
    write fails with ENOSPC, as write(2) behaves when a file system fills up."""

    def __init__(self, path, room):
        self.fh, self.room = open(path, "wb", buffering=0), room

    def writable(self):
        return True

    def write(self, b):
        if self.room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = self.fh.write(bytes(b[: self.room]))
        self.room -= n
        return n

    def close(self):
        self.fh.close()
        super().close()


def _log_on_full_disk(monkeypatch, room):
    real_open = pathlib.Path.open

    def fake_open(self, mode="r", *a, **kw):
        if self.suffix == ".jsonl" and mode == "w":
            return io.TextIOWrapper(io.BufferedWriter(_NearlyFullDisk(self, room)))
        return real_open(self, mode, *a, **kw)

    monkeypatch.setattr(pathlib.Path, "open", fake_open)


def _capture_system(monkeypatch):
    import assistron.assembly.system

    built, real = [], assistron.assembly.system.build_system
    monkeypatch.setattr(
        assistron.assembly.system,
        "build_system",
        lambda *a, **kw: built.append(real(*a, **kw)) or built[-1],
    )
    return built


RUN = ["run", "--method", "direct", "--fast", "--no-voice", "--viewer", "off"]
PUSH = [axes_from_controls(left=(0.0, 1.0))]


def test_a_full_disk_under_the_log_stops_the_run_holds_the_arm_and_keeps_whole_lines(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(PUSH, on_end="hold"))
    _log_on_full_disk(monkeypatch, room=40_000)  # about 50 ticks, then ENOSPC mid-line
    built = _capture_system(monkeypatch)
    code = cli.main([*RUN, "--no-record", "--seconds", "20", "--out", str(tmp_path)])
    assert code == 2  # stopped cleanly with a message, not a traceback
    err = capsys.readouterr().err
    text = (tmp_path / "episode_seed0.jsonl").read_text()
    rows = [json.loads(x) for x in text.splitlines()]  # every line a whole tick
    assert text.endswith("\n") and 20 < len(rows) < 100
    assert f"disk full writing {tmp_path / 'episode_seed0.jsonl'}" in err
    assert f"keeps the first {len(rows)} ticks" in err and "free space" in err
    loop = built[0].loop
    assert [r.t for r in loop.records[: len(rows)]] == [r["t"] for r in rows]
    assert max(abs(v) for v in rows[-1]["executed"][:7]) > 0.1  # it was moving when it filled
    hold = loop.records[-3:]  # then the e-stop latched and zero velocity went out
    assert loop.safety.estopped and all(not any(r.executed[:7]) for r in hold)


def test_a_full_disk_under_the_dataset_keeps_the_log_and_the_earlier_episodes(
    tmp_path, monkeypatch, capsys
):
    from assistron.recording import EpisodeWriter

    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(PUSH, on_end="hold"))
    assert cli.main([*RUN, "--seconds", "1", "--out", str(tmp_path)]) == 0  # episode 0
    real_add = EpisodeWriter.add_frame

    def add_frame(self, frame):
        if self.num_buffered_frames == 20:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "file-001.mp4.tmp")
        real_add(self, frame)

    monkeypatch.setattr(EpisodeWriter, "add_frame", add_frame)
    code = cli.main([*RUN, "--seconds", "10", "--seed", "1", "--out", str(tmp_path)])
    assert code == 2
    assert f"disk full writing {tmp_path / 'dataset'}" in capsys.readouterr().err
    rows = [json.loads(x) for x in (tmp_path / "episode_seed1.jsonl").read_text().splitlines()]
    assert len(rows) == 21  # the tick whose frame failed is in the log too
    reader = EpisodeReader(tmp_path / "dataset")
    assert reader.num_episodes == 1 and reader.load_episode(0)["action"].shape == (15, 8)
    assert not list((tmp_path / "dataset").rglob("*.tmp-*"))  # no half-written episode left


def test_a_disk_that_fills_only_for_the_timeline_figure_is_a_warning(tmp_path, monkeypatch, caplog):
    from assistron.experiments import figures

    def full(*a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(PUSH, on_end="hold"))
    monkeypatch.setattr(figures, "plot_mode_timeline", full)
    assert cli.main([*RUN, "--seconds", "1", "--out", str(tmp_path)]) == 0
    assert "no mode-timeline figure" in caplog.text
    assert EpisodeReader(tmp_path / "dataset").num_episodes == 1


@pytest.mark.parametrize(
    ("signum", "code", "name"),
    [
        (signal.SIGTERM, 128 + signal.SIGTERM, "SIGTERM"),
        (signal.SIGINT, 0, "Ctrl-C"),
    ],
)
def test_sigterm_or_ctrl_c_holds_the_arm_and_saves_the_log_and_the_episode(
    tmp_path, signum, code, name
):
    cmd = pushing_run(tmp_path)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "episode_seed0.jsonl"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and log.read_text().count("\n") >= 20:
                break
            time.sleep(0.1)
        os.kill(proc.pid, signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    rows = [json.loads(x) for x in log.read_text().splitlines()]
    assert 20 <= len(rows) < 900
    assert all(not any(r["executed"][:7]) for r in rows[-3:])  # held, and the hold is logged
    assert any(f"e-stop latched (run stopped by {name})" in v for v in rows[-1]["violations"])
    ep = EpisodeReader(tmp_path / "dataset").load_episode(0)
    assert ep["action"].shape == (len(rows), 8)  # the dataset episode has every logged tick


def test_run_shows_the_key_map_a_status_and_saves_a_rerun_recording(tmp_path, monkeypatch, capsys):
    import rerun as rr  # the recording is read back with Rerun's own reader

    frames = [axes_from_controls(left=(0.0, 1.0))] * 10
    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(frames))
    code = cli.main(
        [
            "run",
            "--method",
            "direct",
            "--seconds",
            "1",
            "--fast",
            "--no-voice",
            "--viewer",
            "off",
            "--save-rrd",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr()
    assert "grasp" in out.out and "e-stop" in out.out  # the controls, at start
    store = rr.chunk.RrdReader(tmp_path / "episode_seed0.rrd").stream().collect()
    entities = {c.entity_path.lstrip("/") for c in store.stream()}
    assert {"status", "camera/wrist", "camera/exterior", "prompt"} <= entities
