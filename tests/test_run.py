"""``assistron run`` end to end, headless, with a scripted pad standing in for the person."""

import json

from assistron import cli, run
from assistron.sim.recording import EpisodeReader
from assistron.teleop.devices import ScriptedTeleop
from assistron.teleop.mapping import axes_from_controls


def test_run_logs_every_tick_saves_the_episode_and_the_timeline(tmp_path, monkeypatch):
    frames = [axes_from_controls(left=(0.0, 1.0))] * 10 + [axes_from_controls(pressed=("a",))] * 5
    monkeypatch.setattr(run, "_device", lambda args: ScriptedTeleop(frames))
    code = cli.main(["run", "--method", "direct", "--seconds", "2", "--fast", "--no-voice",
                     "--viewer", "off", "--out", str(tmp_path)])  # fmt: skip
    assert code == 0
    rows = [json.loads(x) for x in (tmp_path / "episode_seed0.jsonl").read_text().splitlines()]
    assert len(rows) == 30 and rows[0]["user_qd"] is not None
    assert rows[12]["executed"][7] == 1.0  # the A press closed the gripper
    reader = EpisodeReader(tmp_path / "dataset")
    ep = reader.load_episode(0)
    assert reader.num_episodes == 1 and ep["action"].shape == (30, 8)
    assert ep["observation.images.wrist"].shape == (30, 224, 224, 3)
    assert (tmp_path / "mode_timeline_seed0.png").stat().st_size > 5_000


def test_run_without_models_names_the_fix(tmp_path, monkeypatch, capsys):
    from assistron.policies.embedded import policy

    monkeypatch.setattr(policy, "DEFAULT_CHECKPOINT", tmp_path / "none.pt")
    code = cli.main(["run", "--method", "vla", "--no-voice", "--out", str(tmp_path)])
    assert code == 2  # a user error (exit 2, no traceback), naming the fix
    assert "assistron policy train" in capsys.readouterr().err
