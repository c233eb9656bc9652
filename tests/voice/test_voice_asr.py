"""Whisper end to end: espeak-ng speaks each sub-task prompt, the prompt reaches the policy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistron.voice import models, tts
from assistron.voice.asr import Transcriber, load_audio
from assistron.voice.errors import HEARD_NOTHING, AudioReadError, NoSpeechError
from assistron.voice.pipeline import VoicePipeline
from assistron.voice.prompts import corpus_wer, task_prompts

INSTALLED = models.available_packaged_models()
# `make test` installs espeak-ng, sox and the packaged Whisper weights: a missing one is a
# failed set-up, and these tests say so instead of skipping.


@pytest.fixture(scope="module")
def transcriber() -> Transcriber:
    """tiny.en keeps the default test run short; base runs in the slow tests."""
    return Transcriber("tiny.en", cpu_threads=1)


def _each_prompt(transcriber: Transcriber) -> None:
    pipe = VoicePipeline(transcriber)
    refs, hyps = [], []
    for key, prompt in task_prompts().items():
        cmd = pipe.hear(tts.synthesize(prompt, tts.DEFAULT_VOICE))
        assert not cmd.heard_nothing
        assert cmd.match is not None and cmd.match.subtask == key, cmd.transcript.text
        assert cmd.prompt == prompt
        assert cmd.transcript.duration > 0.5 and cmd.transcript.elapsed > 0
        refs.append(prompt)
        hyps.append(cmd.transcript.text)
    assert corpus_wer(zip(refs, hyps, strict=True)) < 0.35


def test_each_subtask_prompt_reaches_the_policy(transcriber: Transcriber) -> None:
    """Default voice, tiny.en: every spoken sub-task prompt is recovered exactly."""
    _each_prompt(transcriber)


@pytest.mark.slow
def test_each_subtask_prompt_reaches_the_policy_base() -> None:
    """Same with the joined base model."""
    _each_prompt(Transcriber("base", cpu_threads=2))


def test_silence_is_heard_as_nothing(transcriber: Transcriber) -> None:
    tr = transcriber.transcribe(np.zeros(16_000 * 2, dtype=np.float32))
    assert tr.is_empty and tr.text == "" and tr.duration == pytest.approx(2.0)
    with pytest.raises(NoSpeechError, match="hold X and speak again"):
        tr.require_text()
    cmd = VoicePipeline(transcriber).hear(np.zeros(0, dtype=np.float32))  # a tap
    assert cmd.heard_nothing and cmd.message == HEARD_NOTHING and cmd.prompt is None


def test_bad_audio_is_a_clear_error(transcriber: Transcriber, tmp_path: Path) -> None:
    with pytest.raises(AudioReadError, match="NaN"):
        transcriber.transcribe(np.full(16_000, np.nan, dtype=np.float32))
    bad = tmp_path / "x.wav"
    bad.write_text("not audio")
    with pytest.raises(AudioReadError):
        transcriber.transcribe(bad)
    with pytest.raises(AudioReadError, match="not found"):
        transcriber.transcribe(tmp_path / "missing.mp3")
    with pytest.raises(AudioReadError, match=r"\[-1, 1\]"):
        load_audio(np.full(100, 300.0, dtype=np.float32))


def test_other_sample_rate_is_resampled(transcriber: Transcriber) -> None:
    from assistron.voice.capture import resample

    audio = tts.synthesize("open the drawer")
    at8k = resample(audio, 16_000, 8_000)
    cmd = VoicePipeline(transcriber).hear(at8k, sample_rate=8_000)
    assert cmd.transcript.duration == pytest.approx(audio.size / 16_000, abs=0.01)
    assert cmd.prompt == "open the drawer"


@pytest.mark.slow
@pytest.mark.parametrize("model", ["base", "tiny.en"])
def test_all_voices_with_vocabulary_bias(model: str) -> None:
    """Five espeak voices x five prompts: matched accuracy stays high despite a high raw WER."""
    assert model in INSTALLED, f"{model} weights missing: run `make setup`"
    pipe = VoicePipeline(Transcriber(model, cpu_threads=2))
    hits, refs, hyps = 0, [], []
    for key, prompt in task_prompts().items():
        for voice in tts.TEST_VOICES:
            cmd = pipe.hear(tts.synthesize(prompt, voice))
            hits += cmd.match is not None and cmd.match.subtask == key
            refs.append(prompt)
            hyps.append(cmd.transcript.text)
    n = len(refs)
    floor = 0.9 if model == "base" else 0.7
    assert hits / n >= floor, list(zip(refs, hyps, strict=True))
    assert corpus_wer(zip(refs, hyps, strict=True)) < 0.5
