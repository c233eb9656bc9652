"""Errors of the voice layer: each names what the user can do about it."""

from __future__ import annotations

from assistron.errors import UserError

HEARD_NOTHING = "heard nothing, hold X and speak again"


class VoiceError(UserError):
    """Base class of voice errors; the CLI prints them without a traceback."""


class AsrModelNotFoundError(VoiceError):
    """No usable CTranslate2 Whisper model (neither packaged weights nor a user path)."""


class AsrModelCorruptError(VoiceError):
    """Weights exist but fail verification (size or checksum)."""


class AudioReadError(VoiceError):
    """Audio that cannot be read or is not usable speech input (empty, NaN, wrong shape)."""


class NoInputDeviceError(VoiceError):
    """No microphone / input audio device is available."""


class NoSpeechError(VoiceError):
    """The recording held no speech (VAD removed everything, or Whisper returned nothing)."""

    def __init__(self, message: str = HEARD_NOTHING) -> None:
        super().__init__(message)


class TtsUnavailableError(VoiceError):
    """espeak-ng or sox is missing."""
