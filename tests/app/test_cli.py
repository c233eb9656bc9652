"""The ``assistron`` command line: help, the demo, and user errors without tracebacks."""

import argparse
import json

import pytest

from assistron.app import cli

EXPECTED_COMMANDS = {"demo", "run", "sim", "experiment", "voice", "detector", "policy"}


def test_help_lists_every_command_group(capsys):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert EXPECTED_COMMANDS <= set(sub.choices)
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in EXPECTED_COMMANDS)


def test_demo_writes_figure_and_report(tmp_path, capsys):
    assert cli.main(["demo", "--out", str(tmp_path), "--samples", "400", "--skip-scene"]) == 0
    assert (tmp_path / "guidance_bimodal.png").stat().st_size > 10_000
    rows = {
        r["method"]: r for r in json.loads((tmp_path / "guidance_demo.json").read_text())["rows"]
    }
    assert rows["posterior guidance (paper, J=I)"]["right_mode"] > 0.9
    assert rows["linear blending (alpha=0.5)"]["between"] > 0.3
    assert "| method |" in capsys.readouterr().out


def test_user_error_is_a_message_not_a_traceback(tmp_path, capsys):
    assert cli.main(["demo", "--out", str(tmp_path), "--samples", "5"]) == 2
    assert "--samples must be at least 100" in capsys.readouterr().err


def test_demo_compares_like_with_like(monkeypatch, tmp_path):
    """The short demo's table stands alone: no paper numbers beside a drawer-only 60 s run,
    and a line says what it shows; a run of the paper's protocol gets them."""
    import argparse

    from assistron.app import demo
    from assistron.experiments import scene_recovery, sweep

    seen = {}

    def fake_report(results, out, title=None, paper=True, note=None):
        seen.update(paper=paper, note=note)
        return {
            "markdown": scene_recovery.markdown(_summary(), title or "", paper, note),
            "figures": {},
        }

    monkeypatch.setattr(sweep, "run_sweep", lambda *a, **k: [])
    monkeypatch.setattr(scene_recovery, "report", fake_report)
    args = argparse.Namespace(
        subtasks="open_drawer",
        users="expert",
        policy=None,
        detector=None,
        out=tmp_path,
        seed=0,
        time_limit=60.0,
        workers=1,
    )
    demo.scene_recovery_demo(args)
    assert seen["paper"] is False and "not the paper's protocol" in seen["note"]
    short = scene_recovery.markdown(_summary(), "t", seen["paper"], seen["note"])
    assert "13.7%" not in short and "(paper)" not in short and "56.5%" not in short
    full = scene_recovery.markdown(_summary(), "t")
    assert "(13.7%)" in full
    assert scene_recovery.is_paper_protocol((), 420.0)
    assert not scene_recovery.is_paper_protocol(("open_drawer",), 420.0)
    assert not scene_recovery.is_paper_protocol((), 60.0)


def _summary():
    row = {
        "n": 1,
        "partial_success_mean": 1.0,
        "completion_time_mean": 30.0,
        "completion_time_std": 0.0,
        "active_share_mean": 0.1,
        "joystick_share_mean": 0.0,
        "voice_share_mean": 0.1,
        "timed_out": 0,
        "success_rate_per_subtask": {"open_drawer": 1.0},
    }
    return {"methods": {"vla": row, "assistron": dict(row)}, "tests": {}}
