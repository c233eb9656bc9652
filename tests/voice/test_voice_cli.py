"""``assistron voice ...`` command group (registered on a fresh parser)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from assistron.errors import UserError
from assistron.voice import capture
from assistron.voice.cli import register
from assistron.voice.errors import AsrModelNotFoundError, NoInputDeviceError


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="assistron")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_voice_without_subcommand_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["voice"]) == 2
    assert "transcribe" in capsys.readouterr().out


def test_match(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["voice", "match", "Put", "the", "drape", "in", "the", "drawer"]) == 0
    out = capsys.readouterr().out
    assert '"put the grape in the drawer"' in out and "matched grape_in_drawer" in out


def test_bad_model_path_is_a_user_error(tmp_path: Path) -> None:
    wav = tmp_path / "x.wav"
    wav.write_bytes(b"")
    with pytest.raises(AsrModelNotFoundError) as exc:
        run(["voice", "transcribe", str(wav), "--asr-model", str(tmp_path / "none")])
    assert isinstance(exc.value, UserError) and "--asr-model" in str(exc.value)


def test_record_without_microphone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(capture, "list_input_devices", lambda: [])
    with pytest.raises(NoInputDeviceError, match="connect a microphone or pass a WAV file"):
        run(["voice", "record", "--once"])


def test_models_lists_installed(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["voice", "models"]) == 0
    out = capsys.readouterr().out
    assert any(line.split()[1] == "ok" for line in out.splitlines())


def test_say_then_transcribe_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wav = tmp_path / "cmd.wav"
    silent = tmp_path / "silence.wav"
    assert (
        run(
            ["voice", "say", "put", "the", "toothpaste", "in", "the", "blue", "cup", "-o", str(wav)]
        )
        == 0
    )
    capture.write_wav(silent, np.zeros(16_000, dtype=np.float32))
    capsys.readouterr()
    rc = run(
        [
            "voice",
            "transcribe",
            str(wav),
            str(silent),
            "--asr-model",
            "tiny.en",
            "--threads",
            "1",
            "--json",
        ]
    )
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert rc == 1  # the silent file held no speech
    assert lines[0]["subtask"] == "toothpaste_in_blue_cup"
    assert lines[0]["prompt"] == "put the toothpaste in the blue cup"
    assert lines[1]["prompt"] is None and "hold X" in lines[1]["message"]
