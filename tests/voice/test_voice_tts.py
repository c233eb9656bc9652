"""espeak-ng + sox test speech."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistron.voice import tts
from assistron.voice.capture import read_wav
from assistron.voice.errors import TtsUnavailableError


def test_synthesize_gives_16k_mono_speech(tmp_path: Path) -> None:
    path = tts.synthesize_to_wav("open the drawer", tmp_path / "s.wav")
    audio = read_wav(path)
    assert audio.dtype == np.float32
    assert 0.8 < audio.size / 16_000 < 4.0  # three words plus 2 x 0.3 s padding
    assert np.max(np.abs(audio[:1600])) < 1e-3  # leading silence pad
    assert np.sqrt(np.mean(audio**2)) > 0.01  # there is sound


def test_voices_differ_in_speed() -> None:
    slow = tts.synthesize("put the grape in the drawer", tts.TtsVoice("s", "en-us", 120))
    fast = tts.synthesize("put the grape in the drawer", tts.TtsVoice("f", "en-us", 220))
    assert slow.size > 1.3 * fast.size


def test_missing_tools_name_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tts.shutil, "which", lambda name: None)
    assert not tts.tts_available()
    with pytest.raises(TtsUnavailableError, match="apt-get install espeak-ng sox"):
        tts.synthesize("hello")


def test_empty_text_rejected() -> None:
    with pytest.raises(ValueError):
        tts.synthesize_to_wav("  ", "unused.wav")
