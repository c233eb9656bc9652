"""The ``assistron`` command line: help, the demo, and user errors without tracebacks."""

import argparse
import json

import pytest

from assistron import cli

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
