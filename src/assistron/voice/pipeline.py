"""Utterance -> VLA prompt in one call: transcribe, then match to the known sub-task prompts."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assistron.voice.asr import Transcriber, Transcript
from assistron.voice.capture import SAMPLE_RATE
from assistron.voice.errors import HEARD_NOTHING
from assistron.voice.prompts import (
    MatcherConfig,
    PromptMatch,
    PromptMatcher,
    normalize,
    vocabulary_prompt,
)


@dataclass(frozen=True)
class VoiceCommand:
    """A heard command. ``prompt`` is None when nothing was heard (show ``message``)."""

    prompt: str | None
    transcript: Transcript
    match: PromptMatch | None
    message: str

    @property
    def heard_nothing(self) -> bool:
        """True when the utterance held no words; the caller keeps the previous prompt."""
        return self.prompt is None


class VoicePipeline:
    """``Transcriber`` + ``PromptMatcher``; ``prompts=None`` uses the five sub-task prompts.

    Pass ``match=False`` to send the cleaned transcript as is (no known prompt set).
    ``bias_vocabulary`` gives Whisper the task words as ``initial_prompt`` (unless the
    transcriber has its own); it cuts WER on synthetic speech by about two thirds.
    """

    def __init__(
        self,
        transcriber: Transcriber,
        prompts: Mapping[str, str] | None = None,
        matcher_config: MatcherConfig | None = None,
        match: bool = True,
        bias_vocabulary: bool = True,
    ) -> None:
        self.transcriber = transcriber
        self.matcher = PromptMatcher(prompts, matcher_config) if match else None
        use_hint = bias_vocabulary and transcriber.initial_prompt is None
        self.hint = vocabulary_prompt(prompts) if use_hint else None

    def hear(self, audio: np.ndarray | str | Path, sample_rate: int = SAMPLE_RATE) -> VoiceCommand:
        """Transcribe one utterance and turn it into a prompt (or an explicit "heard nothing")."""
        tr = self.transcriber.transcribe(audio, sample_rate, initial_prompt=self.hint)
        if tr.is_empty:
            return VoiceCommand(None, tr, None, HEARD_NOTHING)
        if self.matcher is None:
            cleaned = normalize(tr.text)
            if not cleaned:
                return VoiceCommand(None, tr, None, HEARD_NOTHING)
            return VoiceCommand(cleaned, tr, None, f'heard "{tr.text}"')
        m = self.matcher.match(tr.text)
        if not m.cleaned:
            return VoiceCommand(None, tr, m, HEARD_NOTHING)
        how = f"matched {m.subtask} ({m.score:.2f})" if m.matched else "passed through"
        return VoiceCommand(m.prompt, tr, m, f'heard "{tr.text}" -> "{m.prompt}" [{how}]')
