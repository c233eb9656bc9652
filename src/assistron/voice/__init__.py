"""Voice layer: push-to-talk capture, offline Whisper transcription, prompt clean-up.

``PushToTalkRecorder`` (hold X) -> ``Transcriber.transcribe`` (faster-whisper, weights from PyPI
packages, see :mod:`assistron.voice.models`) -> ``PromptMatcher.match`` -> VLA prompt;
``VoicePipeline.hear`` does the last two in one call. Names are imported lazily, so
``import assistron.voice`` stays cheap; faster-whisper and sounddevice load only when used.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "Segment": "asr",
    "Transcriber": "asr",
    "Transcript": "asr",
    "load_audio": "asr",
    "CaptureConfig": "capture",
    "PushToTalkRecorder": "capture",
    "read_wav": "capture",
    "write_wav": "capture",
    "HEARD_NOTHING": "errors",
    "AsrModelCorruptError": "errors",
    "AsrModelNotFoundError": "errors",
    "AudioReadError": "errors",
    "NoInputDeviceError": "errors",
    "NoSpeechError": "errors",
    "TtsUnavailableError": "errors",
    "VoiceError": "errors",
    "prepare_packaged_model": "models",
    "resolve_asr_model": "models",
    "VoiceCommand": "pipeline",
    "VoicePipeline": "pipeline",
    "task_prompts": "prompts",
    "MatcherConfig": "prompts",
    "PromptMatch": "prompts",
    "PromptMatcher": "prompts",
    "corpus_wer": "prompts",
    "normalize": "prompts",
    "vocabulary_prompt": "prompts",
    "word_error_rate": "prompts",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"assistron.voice.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'assistron.voice' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
