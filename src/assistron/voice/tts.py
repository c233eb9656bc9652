"""Synthetic test speech: espeak-ng speaks a prompt, sox converts it to 16 kHz mono WAV.

espeak-ng is a formant synthesizer, far from natural speech, so it is a *hard* test for Whisper
(it is what makes "grape" come out as "drape"): word error rates measured on it are pessimistic.
Debian packages: ``espeak-ng`` and ``sox``.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assistron.errors import ConfigError
from assistron.voice.capture import SAMPLE_RATE, read_wav
from assistron.voice.errors import TtsUnavailableError


@dataclass(frozen=True)
class TtsVoice:
    """An espeak-ng voice: ``voice`` (``-v``, e.g. ``en-us+f3``), ``speed`` in words/min, pitch."""

    name: str
    voice: str = "en-us"
    speed: int = 160
    pitch: int = 50
    pad_seconds: float = 0.3  # silence around the words, as a push-to-talk clip has


#: A few accents, speeds and a female variant; used by tests and benchmarks/voice.py.
TEST_VOICES: tuple[TtsVoice, ...] = (
    TtsVoice("us-160", "en-us", 160),
    TtsVoice("us-f-140", "en-us+f3", 140, pitch=65),
    TtsVoice("gb-175", "en-gb", 175),
    TtsVoice("gb-rp-130", "en-gb-x-rp", 130),
    TtsVoice("scotland-200", "en-gb-scotland", 200),
)
DEFAULT_VOICE = TEST_VOICES[0]


def tts_available() -> bool:
    """True when both espeak-ng and sox are on PATH."""
    return shutil.which("espeak-ng") is not None and shutil.which("sox") is not None


def _require_tools() -> tuple[str, str]:
    espeak, sox = shutil.which("espeak-ng"), shutil.which("sox")
    missing = [n for n, p in (("espeak-ng", espeak), ("sox", sox)) if p is None]
    if missing:
        raise TtsUnavailableError(
            f"{' and '.join(missing)} not found; install with `apt-get install espeak-ng sox`"
        )
    assert espeak is not None and sox is not None
    return espeak, sox


def synthesize_to_wav(
    text: str, out_path: str | Path, voice: TtsVoice = DEFAULT_VOICE, timeout: float = 30.0
) -> Path:
    """Speak ``text`` into a 16 kHz mono 16-bit WAV file at ``out_path``."""
    if not text.strip():
        raise ConfigError("nothing to synthesize: empty text; pass the words to say")
    espeak, sox = _require_tools()
    out = Path(out_path)
    with tempfile.TemporaryDirectory(prefix="assistron-tts-") as tmp:
        raw = Path(tmp) / "espeak.wav"
        cmd = [espeak, "-v", voice.voice, "-s", str(voice.speed), "-p", str(voice.pitch)]
        cmd += ["-w", str(raw), "--", text]
        conv = [sox, str(raw), "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(out)]
        if voice.pad_seconds > 0:
            conv += ["pad", str(voice.pad_seconds), str(voice.pad_seconds)]
        for c in (cmd, conv):
            res = subprocess.run(c, capture_output=True, text=True, timeout=timeout, check=False)
            if res.returncode != 0:
                raise TtsUnavailableError(
                    f"`{Path(c[0]).name}` failed ({res.returncode}): {res.stderr.strip()[:300]}"
                )
    return out


def synthesize(text: str, voice: TtsVoice = DEFAULT_VOICE) -> np.ndarray:
    """Speak ``text``; 16 kHz mono float32 samples."""
    with tempfile.TemporaryDirectory(prefix="assistron-tts-") as tmp:
        path = synthesize_to_wav(text, Path(tmp) / "speech.wav", voice)
        return read_wav(path)
