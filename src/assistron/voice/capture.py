"""Audio in: push-to-talk microphone capture (sounddevice) and WAV files, as 16 kHz mono float32.

``PushToTalkRecorder`` opens an input stream when the talk button (X on the gamepad) goes down
and returns the utterance when it comes up; feed it the button state every control step with
:meth:`PushToTalkRecorder.update`. ``sounddevice`` (PortAudio) is imported lazily, so the rest
of the voice layer works on machines without audio hardware or ``libportaudio2``.
"""

from __future__ import annotations

import threading
import wave
from collections.abc import Callable
from dataclasses import dataclass
from math import gcd
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from assistron.voice.errors import AudioReadError, NoInputDeviceError

SAMPLE_RATE = 16_000
NO_DEVICE_FIX = "connect a microphone or pass a WAV file (assistron voice transcribe FILE.wav)"


@dataclass
class CaptureConfig:
    """Microphone capture settings (Whisper wants 16 kHz mono float32)."""

    sample_rate: int = SAMPLE_RATE
    channels: int = 1
    device: int | str | None = None  # sounddevice device index / name substring; None = default
    block_seconds: float = 0.05
    max_seconds: float = 30.0  # a stuck button never records forever
    min_seconds: float = 0.25  # shorter presses are treated as accidental taps (empty result)


# --------------------------------------------------------------------------- WAV files


def resample(audio: np.ndarray, orig_sr: int, target_sr: int = SAMPLE_RATE) -> np.ndarray:
    """Polyphase resampling (``scipy.signal.resample_poly``) of a 1-D float signal."""
    if orig_sr <= 0 or target_sr <= 0:
        raise AudioReadError(f"invalid sample rates {orig_sr} -> {target_sr}")
    audio = np.asarray(audio, dtype=np.float32)
    if orig_sr == target_sr or audio.size == 0:
        return audio
    from scipy.signal import resample_poly

    g = gcd(int(orig_sr), int(target_sr))
    out = resample_poly(audio.astype(np.float64), target_sr // g, orig_sr // g)
    return out.astype(np.float32)


def to_float32_mono(audio: np.ndarray) -> np.ndarray:
    """Integer PCM or float, mono or (samples, channels) -> mono float32 in [-1, 1]."""
    a = np.asarray(audio)
    if a.dtype.kind == "i":
        a = a.astype(np.float32) / float(-np.iinfo(a.dtype).min)
    elif a.dtype.kind == "u":  # 8-bit WAV is unsigned, centred at 128
        mid = float(np.iinfo(a.dtype).max + 1) / 2.0
        a = (a.astype(np.float32) - mid) / mid
    elif a.dtype.kind == "f":
        a = a.astype(np.float32, copy=False)
    else:
        raise AudioReadError(f"unsupported audio sample type {a.dtype}")
    if a.ndim == 2:
        a = a.mean(axis=1, dtype=np.float32)
    elif a.ndim != 1:
        raise AudioReadError(f"audio must be 1-D or (samples, channels), got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def read_wav(path: str | Path, target_sr: int = SAMPLE_RATE) -> np.ndarray:
    """Read a WAV file as mono float32 at ``target_sr`` (resampled if needed)."""
    p = Path(path)
    if not p.is_file():
        raise AudioReadError(f"audio file {p} not found")
    from scipy.io import wavfile

    try:
        sr, data = wavfile.read(p)
    except (ValueError, OSError, EOFError) as exc:
        raise AudioReadError(f"cannot read {p} as WAV ({exc}); pass a PCM WAV file") from exc
    audio = to_float32_mono(data)
    if not np.all(np.isfinite(audio)):
        raise AudioReadError(f"{p} contains NaN or infinite samples")
    return resample(audio, int(sr), target_sr)


def write_wav(path: str | Path, audio: np.ndarray, sample_rate: int = SAMPLE_RATE) -> Path:
    """Write mono float audio as 16-bit PCM WAV (clipped to [-1, 1])."""
    p = Path(path)
    pcm = (np.clip(to_float32_mono(audio), -1.0, 1.0) * 32767.0).astype("<i2")
    with wave.open(str(p), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(pcm.tobytes())
    return p


# --------------------------------------------------------------------------- microphone


class InputStream(Protocol):
    """What the recorder needs from ``sounddevice.InputStream``."""

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


StreamFactory = Callable[..., InputStream]


def _import_sounddevice() -> Any:
    try:
        import sounddevice
    except ImportError as exc:
        raise NoInputDeviceError(
            "sounddevice is not installed; `pip install sounddevice` (and `apt-get install "
            f"libportaudio2`), or {NO_DEVICE_FIX}"
        ) from exc
    except OSError as exc:  # PortAudio library missing
        raise NoInputDeviceError(
            f"PortAudio not found ({exc}); `apt-get install libportaudio2`, or {NO_DEVICE_FIX}"
        ) from exc
    return sounddevice


def list_input_devices() -> list[dict[str, Any]]:
    """Input-capable devices as sounddevice reports them (empty list when there are none)."""
    sd = _import_sounddevice()
    try:
        devices = sd.query_devices()
    except Exception:  # PortAudio raises its own error type when the host has no audio at all
        return []
    return [dict(d) for d in devices if int(d.get("max_input_channels", 0)) > 0]


def find_input_device(device: int | str | None = None) -> dict[str, Any]:
    """The input device to record from; raises :class:`NoInputDeviceError` naming the fix."""
    sd = _import_sounddevice()
    inputs = list_input_devices()
    if not inputs:
        raise NoInputDeviceError(f"no input audio device found; {NO_DEVICE_FIX}")
    try:
        info = sd.query_devices(device, kind="input")
    except Exception as exc:
        names = ", ".join(str(d.get("name")) for d in inputs)
        raise NoInputDeviceError(
            f"input audio device {device!r} not usable ({exc}); available: {names}"
        ) from exc
    return dict(info)


class PushToTalkRecorder:
    """Records while the talk button is held: ``start()`` on press, ``stop()`` on release.

    ``stream_factory`` defaults to ``sounddevice.InputStream``; tests pass a fake. The audio
    callback runs on PortAudio's thread and only appends blocks under a lock.
    """

    def __init__(
        self, config: CaptureConfig | None = None, stream_factory: StreamFactory | None = None
    ) -> None:
        self.config = config or CaptureConfig()
        self._factory = stream_factory
        self._stream: InputStream | None = None
        self._blocks: list[np.ndarray] = []
        self._n = 0
        self._lock = threading.Lock()
        self._pressed = False
        self.overflows = 0

    @property
    def is_recording(self) -> bool:
        """True between ``start()`` and ``stop()``."""
        return self._stream is not None

    @property
    def recorded_seconds(self) -> float:
        """Seconds captured so far in the current utterance."""
        return self._n / float(self.config.sample_rate)

    def _callback(self, indata: np.ndarray, frames: int, time: Any, status: Any) -> None:
        if status:
            self.overflows += 1
        with self._lock:
            if self._n >= self.config.max_seconds * self.config.sample_rate:
                return
            block = to_float32_mono(np.array(indata, copy=True))
            self._blocks.append(block)
            self._n += block.size

    def start(self) -> None:
        """Open the input stream and begin a new utterance (no-op if already recording)."""
        if self._stream is not None:
            return
        cfg = self.config
        if self._factory is None:
            sd = _import_sounddevice()
            find_input_device(cfg.device)
            factory: StreamFactory = sd.InputStream
        else:
            factory = self._factory
        with self._lock:
            self._blocks, self._n = [], 0
        try:
            stream = factory(
                samplerate=cfg.sample_rate,
                channels=cfg.channels,
                dtype="float32",
                device=cfg.device,
                blocksize=max(1, int(cfg.block_seconds * cfg.sample_rate)),
                callback=self._callback,
            )
            stream.start()
        except NoInputDeviceError:
            raise
        except Exception as exc:
            raise NoInputDeviceError(
                f"cannot open input audio device ({exc}); {NO_DEVICE_FIX}"
            ) from exc
        self._stream = stream

    def stop(self) -> np.ndarray:
        """Close the stream; the utterance as 16 kHz mono float32 (empty if it was a tap)."""
        stream, self._stream = self._stream, None
        if stream is not None:
            try:
                stream.stop()
            finally:
                stream.close()
        with self._lock:
            audio = np.concatenate(self._blocks) if self._blocks else np.zeros(0, dtype=np.float32)
            self._blocks, self._n = [], 0
        limit = int(self.config.max_seconds * self.config.sample_rate)
        audio = audio[:limit]
        if audio.size < self.config.min_seconds * self.config.sample_rate:
            return np.zeros(0, dtype=np.float32)
        return audio

    def update(self, pressed: bool) -> np.ndarray | None:
        """Feed the button state each control step; returns the utterance on release."""
        was, self._pressed = self._pressed, bool(pressed)
        if pressed and not was:
            self.start()
        elif was and not pressed:
            return self.stop()
        return None

    def close(self) -> None:
        """Stop and discard any recording in progress."""
        if self._stream is not None:
            self.stop()
        self._pressed = False

    def __enter__(self) -> PushToTalkRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
