"""WAV reading/resampling and the push-to-talk recorder (with a fake input stream)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.io import wavfile

from assistron.voice import capture
from assistron.voice.capture import (
    CaptureConfig,
    PushToTalkRecorder,
    read_wav,
    resample,
    to_float32_mono,
    write_wav,
)
from assistron.voice.errors import AudioReadError, NoInputDeviceError


def _tone(sr: int, seconds: float = 1.0, hz: float = 440.0) -> np.ndarray:
    t = np.arange(int(sr * seconds)) / sr
    return (0.5 * np.sin(2 * np.pi * hz * t)).astype(np.float32)


def _peak_hz(x: np.ndarray, sr: int) -> float:
    spec = np.abs(np.fft.rfft(x))
    return float(np.fft.rfftfreq(x.size, 1 / sr)[np.argmax(spec)])


def test_read_wav_resamples_stereo_int16_44k(tmp_path: Path) -> None:
    sr = 44_100
    tone = _tone(sr)
    stereo = np.stack([tone, tone], axis=1)
    path = tmp_path / "a.wav"
    wavfile.write(path, sr, (stereo * 32767).astype(np.int16))
    audio = read_wav(path)
    assert audio.dtype == np.float32 and audio.ndim == 1
    assert audio.size == pytest.approx(16_000, abs=2)
    assert _peak_hz(audio, 16_000) == pytest.approx(440, abs=2)
    assert float(np.max(np.abs(audio))) == pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("dtype", [np.int16, np.int32, np.uint8, np.float32])
def test_pcm_formats_scale_to_unit_range(dtype: Any) -> None:
    x = _tone(16_000, 0.1)
    if dtype is np.uint8:
        pcm = np.round(x * 127 + 128).astype(np.uint8)
    elif dtype is np.float32:
        pcm = x
    else:
        pcm = np.round(x * float(np.iinfo(dtype).max)).astype(dtype)
    y = to_float32_mono(pcm)
    assert y.dtype == np.float32
    np.testing.assert_allclose(y, x, atol=0.01)


def test_write_then_read_roundtrip(tmp_path: Path) -> None:
    x = _tone(16_000, 0.5)
    y = read_wav(write_wav(tmp_path / "r.wav", x))
    np.testing.assert_allclose(y, x, atol=1e-4)


def test_resample_identity_and_8k() -> None:
    x = _tone(8_000, 1.0, 300.0)
    assert resample(x, 16_000, 16_000) is not None
    y = resample(x, 8_000)
    assert y.size == 16_000 and _peak_hz(y, 16_000) == pytest.approx(300, abs=2)


def test_unreadable_audio_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"this is not a RIFF file at all")
    with pytest.raises(AudioReadError, match="cannot read"):
        read_wav(bad)
    with pytest.raises(AudioReadError, match="not found"):
        read_wav(tmp_path / "missing.wav")
    with pytest.raises(AudioReadError, match="shape"):
        to_float32_mono(np.zeros((2, 2, 2), dtype=np.float32))


class FakeStream:
    """Stands in for ``sounddevice.InputStream``: delivers pre-made blocks on ``start``."""

    def __init__(self, blocks: list[np.ndarray], **kwargs: Any) -> None:
        self.kwargs = kwargs
        self.blocks = blocks
        self.started = self.closed = False

    def start(self) -> None:
        self.started = True
        for b in self.blocks:
            self.kwargs["callback"](b.reshape(-1, 1), len(b), None, None)

    def stop(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def _factory(blocks: list[np.ndarray], made: list[FakeStream]) -> Any:
    def make(**kwargs: Any) -> FakeStream:
        s = FakeStream(blocks, **kwargs)
        made.append(s)
        return s

    return make


def test_push_to_talk_press_release() -> None:
    made: list[FakeStream] = []
    blocks = [np.full(800, 0.1 * i, dtype=np.float32) for i in range(10)]  # 0.5 s
    rec = PushToTalkRecorder(stream_factory=_factory(blocks, made))
    assert rec.update(False) is None and not rec.is_recording
    assert rec.update(True) is None and rec.is_recording  # press -> stream opened
    assert made[0].kwargs["samplerate"] == 16_000 and made[0].kwargs["channels"] == 1
    assert made[0].kwargs["dtype"] == "float32"
    assert rec.update(True) is None  # held: still recording, no new stream
    audio = rec.update(False)  # release -> the utterance
    assert audio is not None and audio.size == 8000 and audio.dtype == np.float32
    np.testing.assert_allclose(audio[:800], 0.0)
    np.testing.assert_allclose(audio[-800:], 0.9, rtol=1e-6)
    assert made[0].closed and not rec.is_recording and len(made) == 1


def test_short_tap_gives_empty_and_max_length_caps() -> None:
    made: list[FakeStream] = []
    rec = PushToTalkRecorder(
        CaptureConfig(min_seconds=0.25), _factory([np.ones(1600, np.float32)], made)
    )
    rec.start()
    assert rec.stop().size == 0  # 0.1 s tap
    long = [np.ones(1600, np.float32)] * 30  # 3 s
    rec = PushToTalkRecorder(CaptureConfig(max_seconds=1.0), _factory(long, made))
    rec.start()
    assert rec.stop().size == 16_000


def test_no_input_device_names_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(capture, "list_input_devices", lambda: [])
    with pytest.raises(NoInputDeviceError, match="connect a microphone or pass a WAV file"):
        capture.find_input_device()
    with pytest.raises(NoInputDeviceError, match="no input audio device found"):
        PushToTalkRecorder().start()


def test_stream_open_failure_is_reported() -> None:
    def broken(**kwargs: Any) -> Any:
        raise RuntimeError("PortAudio: device unavailable")

    rec = PushToTalkRecorder(stream_factory=broken)
    with pytest.raises(NoInputDeviceError, match="device unavailable"):
        rec.start()
    assert not rec.is_recording
