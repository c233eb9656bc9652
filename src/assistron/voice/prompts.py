"""From transcript to VLA prompt: normalization, robust matching to known sub-tasks, WER.

Matching scores every known prompt against the transcript with a soft, IDF-weighted token
overlap (standard library ``difflib`` for character similarity, so ASR slips such as "drape"
for "grape" still count), penalizes transcript words that belong to *another* prompt (so "put
the marker in the blue cup" is not forced onto either cup task), and accepts the best prompt
only above ``threshold`` and ``margin`` over the runner-up. Otherwise the cleaned transcript
goes through unchanged: the VLA copes with paraphrases and new instructions.

WER is word-level Levenshtein distance (substitutions + deletions + insertions) / reference
words, implemented here: utterances are a few words, so an O(n*m) dynamic programme is exact
and instant, and it spares a native dependency (jiwer -> rapidfuzz) for 30 lines.
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from difflib import SequenceMatcher
from functools import lru_cache
from itertools import pairwise

from assistron.core.vocabulary import prompts
from assistron.errors import ConfigError


def task_prompts() -> dict[str, str]:
    """The registered tasks' canonical prompts (:mod:`assistron.core.vocabulary`): the default
    vocabulary of matching. Read when a matcher is built, so a task registered later is known
    too."""
    return prompts()


_ONES = (
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
    "fifteen sixteen seventeen eighteen nineteen"
).split()
_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()
_ORDINALS = {"1st": "first", "2nd": "second", "3rd": "third", "4th": "fourth", "5th": "fifth"}
_DISFLUENCIES = frozenset({"um", "uh", "erm", "er", "hmm", "mm", "ah"})

#: Words that carry no task identity; they get zero weight when matching.
STOPWORDS = (
    frozenset(
        """a an the it its this that these those to of for on at in into inside onto within and or
    but please could can would will you robot now then go ahead okay ok hey just me my i we
    want need like let lets us some over there here with from be is are was so also again they
    them their what whats""".split()
    )
    | _DISFLUENCIES
)

#: Matching-only synonyms (the cleaned transcript keeps the user's words).
SYNONYMS: dict[str, str] = {
    "place": "put",
    "drop": "put",
    "move": "put",
    "stick": "put",
    "insert": "put",
    "set": "put",
    "pop": "put",
    "toss": "put",
    "throw": "put",
    "store": "put",
    "take": "put",
    "bring": "put",
    "pull": "open",
    "opened": "open",
    "opening": "open",
    "grapes": "grape",
    "avocados": "avocado",
    "markers": "marker",
    "cups": "cup",
    "mug": "cup",
    "boxes": "box",
    "drawers": "drawer",
    "felt": "marker",
    "tube": "toothpaste",
}


def number_to_words(n: int) -> str:
    """0..999999 as English words ("42" -> "forty two"); larger numbers digit by digit."""
    if n < 0:
        return "minus " + number_to_words(-n)
    if n < 20:
        return _ONES[n]
    if n < 100:
        tens, ones = divmod(n, 10)
        return _TENS[tens] + ("" if ones == 0 else " " + _ONES[ones])
    if n < 1000:
        hundreds, rest = divmod(n, 100)
        return _ONES[hundreds] + " hundred" + ("" if rest == 0 else " " + number_to_words(rest))
    if n < 1_000_000:
        thousands, rest = divmod(n, 1000)
        head = number_to_words(thousands) + " thousand"
        return head + ("" if rest == 0 else " " + number_to_words(rest))
    return " ".join(_ONES[int(d)] for d in str(n))


def _digits_to_words(match: re.Match[str]) -> str:
    token = match.group(0)
    if token in _ORDINALS:
        return _ORDINALS[token]
    digits = re.sub(r"\D", "", token)
    return f" {number_to_words(int(digits))} " if digits else " "


def normalize(text: str) -> str:
    """Lowercase, ASCII-fold, spell out numbers, drop punctuation and disfluencies."""
    t = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii").lower()
    t = t.replace("&", " and ").replace("%", " percent ")
    t = re.sub(r"(?<=\d),(?=\d{3})", "", t)  # 1,000 -> 1000
    t = re.sub(r"\b\d+(st|nd|rd|th)\b|\d+", _digits_to_words, t)
    t = re.sub(r"['`]", "", t)  # what's -> whats
    t = re.sub(r"[^a-z ]+", " ", t)  # hyphens, slashes, punctuation -> space
    return " ".join(w for w in t.split() if w not in _DISFLUENCIES)


def _canon(token: str) -> str:
    return SYNONYMS.get(token, token)


@lru_cache(maxsize=65536)
def token_similarity(a: str, b: str) -> float:
    """Character similarity in [0, 1] (``difflib`` ratio), 0 below 0.6 to ignore chance overlap."""
    if a == b:
        return 1.0
    r = SequenceMatcher(None, a, b, autojunk=False).ratio()
    return r if r >= 0.6 else 0.0


def _joins(words: list[str], longest: int = 3) -> list[str]:
    """Adjacent words glued together, for split compounds ("tooth paste", "have a cado")."""
    out = [a + b for a, b in pairwise(words)]
    for n in range(3, longest + 1):
        out += ["".join(words[i : i + n]) for i in range(len(words) - n + 1)]
    return out


@dataclass(frozen=True)
class PromptMatch:
    """Outcome of matching one transcript; ``prompt`` is what goes to the VLA."""

    prompt: str
    cleaned: str
    raw: str
    subtask: str | None
    score: float
    margin: float
    matched: bool
    scores: dict[str, float] = field(default_factory=dict)


@dataclass
class MatcherConfig:
    """Acceptance rule: best score >= ``threshold`` and best - runner-up >= ``margin``."""

    threshold: float = 0.5
    margin: float = 0.15
    conflict_similarity: float = 0.8  # a word this close to another prompt's word "belongs" to it
    conflict_penalty: float = 0.5  # score factor per conflicting word


class PromptMatcher:
    """Robust matching of transcripts onto a known set of sub-task prompts."""

    def __init__(
        self, prompts: Mapping[str, str] | None = None, config: MatcherConfig | None = None
    ) -> None:
        self.prompts = dict(task_prompts() if prompts is None else prompts)
        if not self.prompts:
            raise ConfigError(
                "PromptMatcher needs at least one known prompt: pass prompts={task: prompt} "
                "(or None for the registered tasks)"
            )
        self.config = config or MatcherConfig()
        self._tokens = {k: self._content(normalize(v)) for k, v in self.prompts.items()}
        n = len(self._tokens)
        df: dict[str, int] = {}
        for toks in self._tokens.values():
            for t in set(toks):
                df[t] = df.get(t, 0) + 1
        self.idf = {t: math.log((n + 1) / (d + 0.5)) for t, d in df.items()}
        self.vocab = frozenset(df)

    @staticmethod
    def _content(cleaned: str) -> list[str]:
        return [_canon(w) for w in cleaned.split() if w not in STOPWORDS]

    def _score(self, key: str, words: list[str], joined: list[str]) -> float:
        ptoks = self._tokens[key]
        if not ptoks or not words:
            return 0.0
        cands = words + joined
        w = [self.idf[p] for p in ptoks]
        recall = sum(
            wi * max(token_similarity(p, c) for c in cands) for p, wi in zip(ptoks, w, strict=True)
        ) / sum(w)
        best = [max(token_similarity(t, p) for p in ptoks) for t in words]
        precision = sum(best) / len(words)
        if recall <= 0 or precision <= 0:
            return 0.0
        score = 2 * precision * recall / (precision + recall)
        own = set(ptoks)
        cfg = self.config
        for t, b in zip(words, best, strict=True):
            if b >= cfg.conflict_similarity:
                continue
            rival = max((token_similarity(t, v) for v in self.vocab if v not in own), default=0.0)
            if rival >= cfg.conflict_similarity:
                score *= cfg.conflict_penalty
        return score

    def scores(self, text: str) -> dict[str, float]:
        """Score of every known prompt for a transcript, in [0, 1]."""
        cleaned = normalize(text)
        words = self._content(cleaned)
        joined = _joins(cleaned.split())
        return {k: self._score(k, words, joined) for k in self.prompts}

    def match(self, text: str) -> PromptMatch:
        """Best known prompt if confident, else the cleaned transcript passed through."""
        cleaned = normalize(text)
        scores = self.scores(text)
        ranked = sorted(scores.items(), key=lambda kv: kv[1], reverse=True)
        best_key, best = ranked[0]
        second = ranked[1][1] if len(ranked) > 1 else 0.0
        margin = best - second
        ok = bool(cleaned) and best >= self.config.threshold and margin >= self.config.margin
        return PromptMatch(
            prompt=self.prompts[best_key] if ok else cleaned,
            cleaned=cleaned,
            raw=text,
            subtask=best_key if ok else None,
            score=best,
            margin=margin,
            matched=ok,
            scores=scores,
        )


def vocabulary_prompt(prompts: Mapping[str, str] | None = None) -> str:
    """Whisper ``initial_prompt`` listing the task's words ("Open, drawer, ..., blue cup.").

    Runs of non-stopwords of the known prompts, de-duplicated: it biases decoding toward the
    scene vocabulary (what it does to the word error rate: docs/architecture.md, "Voice")
    without dictating whole sentences, so paraphrases still come through as spoken.
    """
    phrases: list[str] = []
    for text in (task_prompts() if prompts is None else prompts).values():
        run: list[str] = []
        for w in [*normalize(text).split(), ""]:
            if w and w not in STOPWORDS:
                run.append(w)
                continue
            if run and " ".join(run) not in phrases:
                phrases.append(" ".join(run))
            run = []
    if not phrases:
        return ""
    return (", ".join(phrases) + ".").capitalize()


@dataclass(frozen=True)
class WordErrors:
    """Word-level alignment counts between a reference and a hypothesis."""

    substitutions: int
    deletions: int
    insertions: int
    reference_words: int

    @property
    def errors(self) -> int:
        """S + D + I."""
        return self.substitutions + self.deletions + self.insertions

    @property
    def wer(self) -> float:
        """(S + D + I) / N; ``inf`` for an empty reference with a non-empty hypothesis."""
        if self.reference_words == 0:
            return 0.0 if self.errors == 0 else math.inf
        return self.errors / self.reference_words


def word_errors(reference: str, hypothesis: str, normalized: bool = True) -> WordErrors:
    """Minimum-edit alignment of word lists (Levenshtein), with S/D/I counts."""
    if normalized:
        reference, hypothesis = normalize(reference), normalize(hypothesis)
    r, h = reference.split(), hypothesis.split()
    # dp[i][j] = (cost, S, D, I) for r[:i] vs h[:j]; ties prefer substitutions
    prev = [(j, 0, 0, j) for j in range(len(h) + 1)]
    for i in range(1, len(r) + 1):
        cur = [(i, 0, i, 0)]
        for j in range(1, len(h) + 1):
            c, s, d, n = prev[j - 1]
            sub = (c, s, d, n) if r[i - 1] == h[j - 1] else (c + 1, s + 1, d, n)
            c, s, d, n = prev[j]
            dele = (c + 1, s, d + 1, n)
            c, s, d, n = cur[j - 1]
            ins = (c + 1, s, d, n + 1)
            cur.append(min(sub, dele, ins, key=lambda x: x[0]))
        prev = cur
    _, s, d, n = prev[-1]
    return WordErrors(s, d, n, len(r))


def word_error_rate(reference: str, hypothesis: str, normalized: bool = True) -> float:
    """WER of one hypothesis; both strings are normalized first unless ``normalized=False``."""
    return word_errors(reference, hypothesis, normalized).wer


def corpus_wer(pairs: Iterable[tuple[str, str]], normalized: bool = True) -> float:
    """Corpus WER: total errors / total reference words over (reference, hypothesis) pairs."""
    errors = words = 0
    for ref, hyp in pairs:
        e = word_errors(ref, hyp, normalized)
        errors += e.errors
        words += e.reference_words
    if words == 0:
        return 0.0 if errors == 0 else math.inf
    return errors / words
