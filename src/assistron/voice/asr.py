"""Whisper transcription with faster-whisper (CTranslate2), fully offline.

``Transcriber`` always loads a local, verified model directory (see :mod:`assistron.voice.models`)
with ``local_files_only=True``, so faster-whisper never reaches for a model hub. Silero VAD (its
ONNX weights ship inside the faster-whisper wheel) drops silence before decoding; a recording
with no speech gives an explicit empty :class:`Transcript` (``is_empty``), which the caller
reports as "heard nothing, hold X and speak again".
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistron.voice.capture import SAMPLE_RATE, read_wav, resample, to_float32_mono
from assistron.voice.errors import HEARD_NOTHING, AudioReadError, NoSpeechError
from assistron.voice.models import resolve_asr_model
from assistron.voice.prompts import normalize


@dataclass(frozen=True)
class Segment:
    """One decoded Whisper segment (times in seconds of the input audio)."""

    start: float
    end: float
    text: str
    avg_logprob: float
    no_speech_prob: float


@dataclass(frozen=True)
class Transcript:
    """Result of one utterance; ``text`` is "" when nothing was heard."""

    text: str
    segments: tuple[Segment, ...]
    duration: float  # seconds of input audio
    speech_duration: float = 0.0  # seconds kept by the VAD
    language: str = "en"
    elapsed: float = 0.0  # wall-clock seconds spent transcribing
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def is_empty(self) -> bool:
        """True when no words were recognised."""
        return not self.text.strip()

    def require_text(self) -> str:
        """The text, or :class:`NoSpeechError` ("heard nothing, hold X and speak again")."""
        if self.is_empty:
            raise NoSpeechError(HEARD_NOTHING)
        return self.text


def echoes_prompt(text: str, prompt: str, min_run: int = 4) -> bool:
    """True when ``text`` repeats ``min_run`` or more consecutive words of ``prompt``."""
    a, b = normalize(text).split(), normalize(prompt).split()
    best = 0
    prev = [0] * (len(b) + 1)
    for x in a:
        cur = [0] * (len(b) + 1)
        for j, y in enumerate(b, 1):
            if x == y:
                cur[j] = prev[j - 1] + 1
                best = max(best, cur[j])
        prev = cur
    return best >= min_run


def _default_threads() -> int:
    return max(1, min(4, os.cpu_count() or 1))


def load_audio(audio: np.ndarray | str | Path, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """Audio array (any rate given by ``sample_rate``) or file -> 16 kHz mono float32."""
    if isinstance(audio, (str, Path)):
        p = Path(audio)
        if p.suffix.lower() in (".wav", ".wave"):
            return read_wav(p)
        if not p.is_file():
            raise AudioReadError(f"audio file {p} not found")
        try:  # mp3/flac/ogg/...: decoded by PyAV, a faster-whisper dependency
            from faster_whisper import decode_audio

            return np.asarray(decode_audio(str(p), sampling_rate=SAMPLE_RATE), dtype=np.float32)
        except Exception as exc:
            raise AudioReadError(f"cannot decode audio file {p}: {exc}") from exc
    if not isinstance(audio, np.ndarray):
        raise AudioReadError(f"expected a numpy array or a file path, got {type(audio).__name__}")
    a = to_float32_mono(audio)
    if not np.all(np.isfinite(a)):
        raise AudioReadError("audio contains NaN or infinite samples")
    if a.size and float(np.max(np.abs(a))) > 1.5:
        peak = float(np.max(np.abs(a)))
        raise AudioReadError(f"float audio must be in [-1, 1] (peak {peak:.1f}); scale it")
    return resample(a, sample_rate, SAMPLE_RATE)


class Transcriber:
    """faster-whisper ``WhisperModel`` with VAD, English, beam search.

    ``model_path``: a CTranslate2 Whisper directory, a packaged model name (``"base"``,
    ``"tiny.en"``) or None for the default (:func:`~assistron.voice.models.resolve_asr_model`).
    ``initial_prompt`` optionally biases the decoder toward the task vocabulary; a decode that
    merely echoes it is redone without it (``Transcript.meta["hint_echo"]`` keeps the echo).
    """

    def __init__(
        self,
        model_path: str | Path | None = None,
        device: str = "cpu",
        compute_type: str = "int8",
        vad: bool = True,
        *,
        language: str = "en",
        beam_size: int = 5,
        cpu_threads: int | None = None,
        initial_prompt: str | None = None,
        vad_min_silence_ms: int = 500,
    ) -> None:
        from faster_whisper import WhisperModel

        self.model_path = resolve_asr_model(model_path)
        self.device = device
        self.compute_type = compute_type
        self.vad = vad
        self.language = language
        self.beam_size = beam_size
        self.cpu_threads = cpu_threads if cpu_threads is not None else _default_threads()
        self.initial_prompt = initial_prompt
        self.vad_min_silence_ms = vad_min_silence_ms
        t0 = time.perf_counter()
        self.model = WhisperModel(
            str(self.model_path),
            device=device,
            compute_type=compute_type,
            cpu_threads=self.cpu_threads,
            local_files_only=True,
        )
        self.load_seconds = time.perf_counter() - t0

    def transcribe(
        self,
        audio: np.ndarray | str | Path,
        sample_rate: int = SAMPLE_RATE,
        initial_prompt: str | None = None,
    ) -> Transcript:
        """Transcribe one utterance (array at ``sample_rate`` or an audio file)."""
        samples = load_audio(audio, sample_rate)
        duration = samples.size / float(SAMPLE_RATE)
        if samples.size == 0:
            return Transcript("", (), 0.0, language=self.language)
        prompt = initial_prompt if initial_prompt is not None else self.initial_prompt
        t0 = time.perf_counter()
        segments, info = self._decode(samples, prompt or None)
        meta: dict[str, Any] = {}
        text = " ".join(s.text for s in segments if s.text).strip()
        if prompt and echoes_prompt(text, prompt):
            # Whisper sometimes copies its initial prompt when the audio is unclear: decode again
            # without the hint rather than send a vocabulary list to the policy.
            meta["hint_echo"] = text
            segments, info = self._decode(samples, None)
            text = " ".join(s.text for s in segments if s.text).strip()
        elapsed = time.perf_counter() - t0
        speech = getattr(info, "duration_after_vad", None)
        return Transcript(
            text=text,
            segments=segments,
            duration=duration,
            speech_duration=float(speech if speech is not None else duration),
            language=str(getattr(info, "language", self.language)),
            elapsed=elapsed,
            meta=meta,
        )

    def _decode(self, samples: np.ndarray, prompt: str | None) -> tuple[tuple[Segment, ...], Any]:
        kwargs: dict[str, Any] = {}
        if self.vad:
            kwargs["vad_parameters"] = {"min_silence_duration_ms": self.vad_min_silence_ms}
        seg_iter, info = self.model.transcribe(
            samples,
            language=self.language,
            beam_size=self.beam_size,
            vad_filter=self.vad,
            initial_prompt=prompt,
            condition_on_previous_text=False,
            **kwargs,
        )
        segments = tuple(
            Segment(
                float(s.start),
                float(s.end),
                s.text.strip(),
                float(s.avg_logprob),
                float(s.no_speech_prob),
            )
            for s in seg_iter  # decoding happens lazily while iterating
        )
        return segments, info
