"""Voice benchmark: espeak-ng speech -> Whisper (faster-whisper, CPU) -> sub-task prompt.

For each packaged model (base, tiny.en), with and without the task-vocabulary hint, over several
espeak-ng voices/speeds and canonical, paraphrased and out-of-set commands, measures raw WER,
matched-prompt accuracy (and wrong matches), and transcription latency per utterance.
Prints a table and writes ``benchmarks/results/voice.json``.

    .venv/bin/python benchmarks/voice.py [--models base tiny.en] [--threads 2] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name
from assistron.voice import models as asr_models
from assistron.voice import tts
from assistron.voice.asr import Transcriber
from assistron.voice.prompts import (
    PromptMatcher,
    corpus_wer,
    task_prompts,
    vocabulary_prompt,
    word_errors,
)

RESULTS = Path(__file__).resolve().parent / "results" / "voice.json"


@dataclass(frozen=True)
class Utterance:
    """What the synthetic user says; ``subtask`` None means no known prompt fits."""

    text: str
    subtask: str | None
    kind: str  # canonical | paraphrase | out_of_set


PARAPHRASES: dict[str, tuple[str, ...]] = {
    "open_drawer": ("please open the drawer", "pull the drawer open"),
    "grape_in_drawer": (
        "drop the grape into the drawer",
        "could you put the grape inside the drawer",
    ),
    "avocado_in_box": ("place the avocado in the box", "put the avocado into the box please"),
    "marker_in_red_cup": ("put the pen in the red cup", "move the marker into the red cup"),
    "toothpaste_in_blue_cup": (
        "put the toothpaste into the blue cup please",
        "drop the toothpaste in the blue mug",
    ),
}
OUT_OF_SET: tuple[str, ...] = (
    "close the drawer",
    "put the marker in the blue cup",
    "move a little to the left",
)


def utterances() -> list[Utterance]:
    """5 canonical prompts, 10 paraphrases, 3 commands outside the known set."""
    out = [Utterance(p, k, "canonical") for k, p in task_prompts().items()]
    out += [Utterance(t, k, "paraphrase") for k, ts in PARAPHRASES.items() for t in ts]
    out += [Utterance(t, None, "out_of_set") for t in OUT_OF_SET]
    return out


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _pct(xs: list[float], q: float) -> float:
    ys = sorted(xs)
    return ys[min(len(ys) - 1, round(q * (len(ys) - 1)))]


def run_config(
    tr: Transcriber,
    hint: str | None,
    audio: dict[tuple[str, str], Any],
    utts: list[Utterance],
    voices: list[tts.TtsVoice],
    matcher: PromptMatcher,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Transcribe and match every (utterance, voice); summary metrics and per-item records."""
    rows: list[dict[str, Any]] = []
    for v in voices:
        for u in utts:
            c0 = time.process_time()  # CPU seconds of all threads: robust to a shared machine
            t = tr.transcribe(audio[(u.text, v.name)], initial_prompt=hint)
            cpu = time.process_time() - c0
            m = matcher.match(t.text)
            e = word_errors(u.text, t.text)
            rows.append(
                {
                    "voice": v.name,
                    "kind": u.kind,
                    "said": u.text,
                    "expected": u.subtask,
                    "heard": t.text,
                    "matched": m.subtask,
                    "score": round(m.score, 3),
                    "prompt": m.prompt,
                    "wer": round(e.wer, 4),
                    "audio_s": round(t.duration, 3),
                    "latency_s": round(t.elapsed, 4),
                    "cpu_s": round(cpu, 4),
                    "hint_echo": "hint_echo" in t.meta,
                }
            )

    def sel(*kinds: str) -> list[dict[str, Any]]:
        return [r for r in rows if r["kind"] in kinds]

    def acc(rs: list[dict[str, Any]]) -> float:
        return sum(r["matched"] == r["expected"] for r in rs) / max(1, len(rs))

    def wer(rs: list[dict[str, Any]]) -> float:
        return corpus_wer((r["said"], r["heard"]) for r in rs)

    in_set = sel("canonical", "paraphrase")
    lat = [r["latency_s"] for r in rows]
    audio_s = [r["audio_s"] for r in rows]
    summary = {
        "utterances": len(rows),
        "wer": wer(rows),
        "wer_canonical": wer(sel("canonical")),
        "wer_paraphrase": wer(sel("paraphrase")),
        "match_accuracy": acc(in_set),
        "match_accuracy_canonical": acc(sel("canonical")),
        "match_accuracy_paraphrase": acc(sel("paraphrase")),
        "wrong_match_rate": sum(
            r["matched"] is not None and r["matched"] != r["expected"] for r in in_set
        )
        / max(1, len(in_set)),
        "pass_through_rate_in_set": sum(r["matched"] is None for r in in_set) / max(1, len(in_set)),
        "out_of_set_pass_through": acc(sel("out_of_set")),
        "heard_nothing": sum(not r["heard"] for r in rows),
        "hint_echo_retries": sum(r["hint_echo"] for r in rows),
        "latency_mean_s": statistics.fmean(lat),
        "latency_median_s": statistics.median(lat),
        "latency_p90_s": _pct(lat, 0.9),
        "cpu_seconds_mean": statistics.fmean(r["cpu_s"] for r in rows),
        # what an idle machine with cpu_threads cores would take if the threads scaled perfectly
        "idle_latency_estimate_s": statistics.fmean(r["cpu_s"] for r in rows) / tr.cpu_threads,
        "audio_mean_s": statistics.fmean(audio_s),
        "real_time_factor": sum(lat) / sum(audio_s),
        "match_accuracy_per_voice": {
            v.name: acc([r for r in in_set if r["voice"] == v.name]) for v in voices
        },
    }
    return summary, rows


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the table; write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", default=["base", "tiny.en"])
    ap.add_argument("--threads", type=int, default=2, help="faster-whisper cpu_threads")
    ap.add_argument("--quick", action="store_true", help="2 voices only")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)

    voices = list(tts.TEST_VOICES[:2] if args.quick else tts.TEST_VOICES)
    utts = utterances()
    matcher = PromptMatcher()
    hint = vocabulary_prompt()
    t0 = time.perf_counter()
    audio = {(u.text, v.name): tts.synthesize(u.text, v) for v in voices for u in utts}
    synth_s = time.perf_counter() - t0

    # upper bound: the matcher on what was actually said (perfect ASR)
    text_only = {
        "match_accuracy": sum(matcher.match(u.text).subtask == u.subtask for u in utts if u.subtask)
        / sum(1 for u in utts if u.subtask),
        "out_of_set_pass_through": sum(
            matcher.match(u.text).subtask is None for u in utts if u.subtask is None
        )
        / len(OUT_OF_SET),
    }
    load0 = os.getloadavg()
    results: dict[str, Any] = {
        "environment": {
            "cpu": cpu_name(),
            "cpu_count": os.cpu_count(),
            "cpu_affinity": len(os.sched_getaffinity(0)),
            "cpu_threads": args.threads,
            "loadavg_start": load0,
            "python": platform.python_version(),
            "faster_whisper": _version("faster-whisper"),
            "ctranslate2": _version("ctranslate2"),
            "compute_type": "int8",
            "beam_size": 5,
            "vad": True,
            "tts": "espeak-ng + sox, 16 kHz mono, 0.3 s padding",
        },
        "voices": [v.__dict__ for v in voices],
        "utterances": [u.__dict__ for u in utts],
        "vocabulary_hint": hint,
        "text_only_matcher": text_only,
        "tts_synthesis_s": synth_s,
        "configs": {},
        "records": {},
    }
    for name in args.models:
        if name not in asr_models.available_packaged_models():
            print(f"[skip] {name}: {asr_models.PACKAGED_MODELS[name].pip_hint}", file=sys.stderr)
            continue
        tr = Transcriber(name, cpu_threads=args.threads)
        tr.transcribe(audio[(utts[0].text, voices[0].name)])  # warm-up, not timed
        for label, h in (("plain", None), ("vocab_hint", hint)):
            key = f"{name}/{label}"
            print(f"[run] {key} ({len(utts) * len(voices)} utterances)", file=sys.stderr)
            summary, rows = run_config(tr, h, audio, utts, voices, matcher)
            summary["load_s"] = tr.load_seconds
            results["configs"][key] = summary
            results["records"][key] = rows
    results["environment"]["loadavg_end"] = os.getloadavg()

    env = results["environment"]
    print(
        f"\nCPU: {env['cpu']} ({env['cpu_affinity']} cores visible), cpu_threads={args.threads},"
        f" load avg {load0[0]:.1f} at start"
    )
    print(
        f"{len(voices)} espeak-ng voices x {len(utts)} utterances; text-only matcher accuracy "
        f"{text_only['match_accuracy']:.2f}, out-of-set pass-through "
        f"{text_only['out_of_set_pass_through']:.2f}\n"
    )
    head = (
        f"{'config':20} {'WER':>6} {'WERcan':>6} {'acc':>6} {'accCan':>6} {'accPar':>6} "
        f"{'wrong':>6} {'oosOK':>6} {'echo':>5} {'lat_s':>6} {'p90_s':>6} {'RTF':>5} {'cpu_s':>6}"
    )
    print(head)
    print("-" * len(head))
    for key, s in results["configs"].items():
        print(
            f"{key:20} {s['wer']:6.3f} {s['wer_canonical']:6.3f} {s['match_accuracy']:6.3f} "
            f"{s['match_accuracy_canonical']:6.3f} {s['match_accuracy_paraphrase']:6.3f} "
            f"{s['wrong_match_rate']:6.3f} {s['out_of_set_pass_through']:6.3f} "
            f"{s['hint_echo_retries']:5d} {s['latency_mean_s']:6.3f} {s['latency_p90_s']:6.3f} "
            f"{s['real_time_factor']:5.2f} {s['cpu_seconds_mean']:6.3f}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(results, indent=1) + "\n")
    print(
        "\nWER: corpus word error rate vs. the words spoken (WERcan: canonical prompts only); acc:"
        " matched sub-task == intended (accCan/accPar: canonical/paraphrases); wrong: matched a"
        " different sub-task; oosOK: out-of-set commands passed through; echo: hint echoes"
        " re-decoded; lat_s/p90_s: wall seconds per utterance; RTF: wall/audio; cpu_s: CPU"
        " seconds per utterance (all threads)."
    )
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
