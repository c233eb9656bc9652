"""Normalization, sub-task matching and WER (pure text, fast)."""

from __future__ import annotations

import math

import pytest

from assistron.voice.prompts import (
    MatcherConfig,
    PromptMatcher,
    corpus_wer,
    normalize,
    number_to_words,
    task_prompts,
    vocabulary_prompt,
    word_error_rate,
    word_errors,
)


@pytest.fixture(scope="module")
def matcher() -> PromptMatcher:
    return PromptMatcher()


def test_normalize_case_punctuation_numbers() -> None:
    assert normalize("Put the Marker-Pen, in the RED cup!") == "put the marker pen in the red cup"
    assert normalize("What's 2 + 2?") == "whats two two"
    assert normalize("um, open the 1st drawer") == "open the first drawer"
    assert normalize("1,250 grapes") == "one thousand two hundred fifty grapes"
    assert normalize("Café") == "cafe"
    assert normalize("  ...  ") == ""


def test_number_to_words() -> None:
    assert number_to_words(0) == "zero"
    assert number_to_words(15) == "fifteen"
    assert number_to_words(42) == "forty two"
    assert number_to_words(300) == "three hundred"
    assert number_to_words(1001) == "one thousand one"


def test_canonical_prompts_match_themselves(matcher: PromptMatcher) -> None:
    for key, prompt in task_prompts().items():
        m = matcher.match(prompt.upper() + ".")
        assert m.matched and m.subtask == key and m.prompt == prompt
        assert m.score == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        # ASR slips seen from Whisper on espeak-ng speech
        ("Put the drape in the drawer.", "grape_in_drawer"),
        ("What's the rape in the drawer?", "grape_in_drawer"),
        ("Put the marker band in the red cup.", "marker_in_red_cup"),
        ("Put the two paste in the blue cup", "toothpaste_in_blue_cup"),
        ("Put the tooth paste in the blue cup.", "toothpaste_in_blue_cup"),
        ("but the ramacardo in the box.", "avocado_in_box"),
        ("Open the door.", "open_drawer"),
        # paraphrases
        ("could you please pull the drawer open", "open_drawer"),
        ("Place the avocado inside the box!", "avocado_in_box"),
        ("put the pen in the red cup", "marker_in_red_cup"),
        ("drop 2 grapes into the drawer", "grape_in_drawer"),
        ("toothpaste into the blue mug", "toothpaste_in_blue_cup"),
    ],
)
def test_noisy_and_paraphrased_transcripts_match(
    matcher: PromptMatcher, text: str, key: str
) -> None:
    m = matcher.match(text)
    assert m.subtask == key, m.scores
    assert m.prompt == task_prompts()[key]
    assert m.score >= matcher.config.threshold and m.margin >= matcher.config.margin


@pytest.mark.parametrize(
    "text",
    [
        "close the drawer",  # a different action on a known object
        "put the marker in the blue cup",  # mixes two sub-tasks: never force one of them
        "put the avocado in the drawer",
        "put it in the cup",  # ambiguous between the cups
        "open the box",
        "move left a bit",
        "thank you",
    ],
)
def test_out_of_set_commands_pass_through(matcher: PromptMatcher, text: str) -> None:
    m = matcher.match(text)
    assert not m.matched and m.subtask is None
    assert m.prompt == normalize(text)


def test_empty_transcript_is_not_matched(matcher: PromptMatcher) -> None:
    m = matcher.match("")
    assert not m.matched and m.prompt == "" and m.score == 0.0


def test_threshold_controls_acceptance() -> None:
    strict = PromptMatcher(config=MatcherConfig(threshold=0.95))
    assert not strict.match("Put the drape in the drawer.").matched
    assert strict.match("put the grape in the drawer").matched


def test_custom_prompt_set() -> None:
    m = PromptMatcher({"wipe": "wipe the table", "stack": "stack the blocks"})
    assert m.match("please wipe the tables").subtask == "wipe"
    assert m.match("stack the blocks").subtask == "stack"
    with pytest.raises(ValueError):
        PromptMatcher({})


def test_vocabulary_prompt_lists_task_words() -> None:
    v = vocabulary_prompt()
    for phrase in ("drawer", "grape", "avocado", "marker pen", "red cup", "toothpaste"):
        assert phrase in v.lower()
    assert " the " not in v  # stopwords are left out


def test_wer_counts() -> None:
    e = word_errors("put the grape in the drawer", "put the drape in drawer")
    assert (e.substitutions, e.deletions, e.insertions, e.reference_words) == (1, 1, 0, 6)
    assert e.wer == pytest.approx(2 / 6)
    e = word_errors("open the drawer", "please open the drawer now")
    assert (e.insertions, e.errors) == (2, 2)
    assert word_error_rate("Open the drawer.", "open the drawer") == 0.0
    assert word_error_rate("open the drawer", "") == 1.0
    assert word_error_rate("a b c", "x y z w") == pytest.approx(4 / 3)
    assert word_error_rate("", "") == 0.0
    assert math.isinf(word_error_rate("", "hello"))
    # without normalization punctuation and case count as errors
    assert word_error_rate("Open the drawer.", "open the drawer", normalized=False) == 2 / 3


def test_wer_matches_bruteforce_levenshtein() -> None:
    import itertools
    import random

    def lev(a: list[str], b: list[str]) -> int:
        if not a or not b:
            return len(a) + len(b)
        return min(lev(a[1:], b) + 1, lev(a, b[1:]) + 1, lev(a[1:], b[1:]) + (a[0] != b[0]))

    rng = random.Random(0)
    vocab = ["put", "the", "grape", "in", "drawer"]
    for n, m in itertools.product(range(5), range(5)):
        r = [rng.choice(vocab) for _ in range(n)]
        h = [rng.choice(vocab) for _ in range(m)]
        assert word_errors(" ".join(r), " ".join(h)).errors == lev(r, h)


def test_corpus_wer_weights_by_reference_length() -> None:
    pairs = [("open the drawer", "open the door"), ("put the grape in the drawer", "")]
    assert corpus_wer(pairs) == pytest.approx((1 + 6) / (3 + 6))


def test_echo_of_the_vocabulary_hint_is_detected() -> None:
    from assistron.voice.asr import echoes_prompt

    hint = vocabulary_prompt()
    assert echoes_prompt("Open, drawer, put, grape, avocado, box, marker pen, red cup.", hint)
    for prompt in task_prompts().values():
        assert not echoes_prompt(prompt, hint)
