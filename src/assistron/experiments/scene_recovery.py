"""Scene recovery (paper Sec. 5.1) with simulated users: Direct joystick, VLA, Assistron.

Per method: completion time (the 7-minute cut counts as failed at 420 s), partial success
(20% per sub-task), and the active-input share (joystick vs voice); the Pearson correlation
between a user's Direct-joystick time and Assistron's improvement; Kruskal-Wallis then pairwise
Wilcoxon signed-rank with Benjamini-Hochberg (every user runs every method, as in the paper).
:func:`report` writes markdown + JSON + the paper's figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistron.control.methods import SCENE_METHODS, get_method
from assistron.experiments import stats
from assistron.experiments.harness import write_json_atomic

PAPER = {
    "direct": {"partial_success": 0.963, "completion_time": 305.9},
    "vla": {"partial_success": 0.137, "completion_time": 420.0},
    "assistron": {
        "partial_success": 0.913,
        "completion_time": 324.5,
        "active_share": 0.565,
        "joystick_share": 0.417,
        "voice_share": 0.148,
    },
}
PEARSON_MIN_N = 10
"""Fewest paired users for the Direct-time vs improvement correlation (the paper had 17)."""


def summarize(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-method means (and per-user values), statistics and the paper's numbers beside."""
    by_method: dict[str, list[dict]] = {}
    for r in results:
        by_method.setdefault(r["method"], []).append(r)
    methods = [m for m in SCENE_METHODS if m in by_method]
    summary: dict[str, Any] = {"methods": {}, "paper": PAPER}
    for m in methods:
        rows = sorted(by_method[m], key=lambda r: (r["user"], r["seed"]))
        arr = {
            k: np.array([r[k] for r in rows], float)
            for k in ("completion_time", "partial_success", "joystick_share", "voice_share")
        }
        summary["methods"][m] = {
            "n": len(rows),
            "users": [r["user"] for r in rows],
            "completion_time_mean": float(arr["completion_time"].mean()),
            "completion_time_std": float(arr["completion_time"].std(ddof=1))
            if len(rows) > 1
            else 0.0,
            "partial_success_mean": float(arr["partial_success"].mean()),
            "timed_out": int(sum(r["timed_out"] for r in rows)),
            "joystick_share_mean": float(arr["joystick_share"].mean()),
            "voice_share_mean": float(arr["voice_share"].mean()),
            "active_share_mean": float((arr["joystick_share"] + arr["voice_share"]).mean()),
            "per_user": {k: v.tolist() for k, v in arr.items()},
            "success_rate_per_subtask": _subtask_rates(rows),
        }
    summary["tests"] = _tests(by_method, methods)
    return summary


def _subtask_rates(rows: list[dict]) -> dict[str, float]:
    names = rows[0]["success"].keys() if rows else []
    return {k: float(np.mean([r["success"].get(k, False) for r in rows])) for k in names}


def _paired(by_method: dict[str, list[dict]], methods: list[str], key: str):
    users = set.intersection(*({(r["user"], r["seed"]) for r in by_method[m]} for m in methods))
    order = sorted(users)
    lookup = {m: {(r["user"], r["seed"]): r[key] for r in by_method[m]} for m in methods}
    return {m: np.array([lookup[m][u] for u in order], float) for m in methods}, order


def _tests(by_method: dict[str, list[dict]], methods: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if len(methods) < 2:
        return out
    for key in ("completion_time", "partial_success"):
        paired, order = _paired(by_method, methods, key)
        if len(order) < 2:
            continue
        try:
            cmp = stats.compare_methods(paired, posthoc="wilcoxon", metric=key)
            out[key] = {"table": cmp.table, "markdown": cmp.markdown}
        except ValueError as exc:  # e.g. every value identical
            out[key] = {"error": str(exc)}
    if "direct" in methods and "assistron" in methods:
        paired, order = _paired(by_method, ["direct", "assistron"], "completion_time")
        direct, ours = paired["direct"], paired["assistron"]
        improvement = direct - ours
        if len(order) < PEARSON_MIN_N:
            out["pearson_direct_time_vs_improvement"] = {
                "r": None,
                "p": None,
                "n": len(order),
                "paper": {"r": 0.762, "p": 0.001},
                "note": f"not computed: {len(order)} paired users (< {PEARSON_MIN_N}); with so "
                "few a correlation says nothing (n = 3 gave r = 0.999, p = 0.026)",
            }
        elif np.std(direct) > 0 and np.std(ours) > 0:
            p = stats.pearson(direct, improvement)
            out["pearson_direct_time_vs_improvement"] = {
                "r": p.r,
                "p": p.pvalue,
                "n": p.n,
                "paper": {"r": 0.762, "p": 0.001},
            }
        else:
            # improvement = direct - constant would correlate perfectly with direct: no evidence
            out["pearson_direct_time_vs_improvement"] = {
                "r": None,
                "p": None,
                "n": len(order),
                "paper": {"r": 0.762, "p": 0.001},
                "note": "not computed: every Assistron time is the same (e.g. all hit the cut), "
                "so the improvement is Direct time minus a constant",
            }
    return out


def is_paper_protocol(subtasks: Sequence[str], time_limit_s: float) -> bool:
    """Whether a run follows the paper's protocol (all five sub-tasks in order, the 7-minute
    cut), so that the paper's numbers may be printed beside it."""
    from assistron.sim.subtasks import PAPER_SUBTASKS

    return tuple(subtasks or PAPER_SUBTASKS) == PAPER_SUBTASKS and abs(time_limit_s - 420) < 1e-6


def markdown(
    summary: dict[str, Any],
    title: str = "Scene recovery (simulated users)",
    paper: bool = True,
    note: str | None = None,
) -> str:
    """The README-style table; the paper's numbers beside ours only when ``paper`` (a run of
    the paper's protocol, :func:`is_paper_protocol`); ``note`` says what the run is."""
    head = (
        (
            "| method | n | partial success (paper) | completion time s (paper) | "
            "active input: joystick + voice (paper) | timed out |"
        )
        if paper
        else (
            "| method | n | partial success | completion time s | active input: joystick + "
            "voice | timed out |"
        )
    )
    lines = [f"# {title}", ""] + ([note, ""] if note else []) + [head, "|---|---|---|---|---|---|"]
    for m, s in summary["methods"].items():
        p = PAPER.get(m, {}) if paper else {}
        ps = f"{s['partial_success_mean']:.1%}"
        ps += f" ({p['partial_success']:.1%})" if "partial_success" in p else ""
        ct = f"{s['completion_time_mean']:.1f} ± {s['completion_time_std']:.1f}"
        ct += f" ({p['completion_time']:.1f})" if "completion_time" in p else ""
        act = (
            f"{s['active_share_mean']:.1%} = {s['joystick_share_mean']:.1%} + "
            f"{s['voice_share_mean']:.1%}"
        )
        if m == "assistron" and paper:
            act += " (56.5% = 41.7% + 14.8%)"
        lines.append(
            f"| {get_method(m).label} | {s['n']} | {ps} | {ct} | {act} | {s['timed_out']} |"
        )
    lines.append("")
    rates = {m: s["success_rate_per_subtask"] for m, s in summary["methods"].items()}
    if rates:
        names = list(next(iter(rates.values())).keys())
        lines += [
            "Success per sub-task:",
            "",
            "| method | " + " | ".join(names) + " |",
            "|---|" + "---|" * len(names),
        ]
        for m, r in rates.items():
            lines.append(
                f"| {get_method(m).label} | " + " | ".join(f"{r[k]:.0%}" for k in names) + " |"
            )
        lines.append("")
    tests = summary.get("tests", {})
    for key in ("completion_time", "partial_success"):
        if "markdown" in tests.get(key, {}):
            lines += [
                f"**{key}** (Kruskal-Wallis, then Wilcoxon signed-rank with BH):",
                "",
                tests[key]["markdown"],
                "",
            ]
    pr = tests.get("pearson_direct_time_vs_improvement")
    if pr and pr.get("r") is None:
        beside = "; paper: r = 0.762, p = 0.001" if paper else ""
        lines.append(
            f"Pearson r between Direct-joystick time and Assistron's improvement: "
            f"{pr['note']} (n = {pr['n']}{beside})."
        )
    elif pr:
        beside = " (paper: r = 0.762, p = 0.001)" if paper else ""
        lines.append(
            f"Pearson r between Direct-joystick time and Assistron's improvement: "
            f"r = {pr['r']:.3f}, p = {pr['p']:.3g}, n = {pr['n']}{beside}."
        )
    return "\n".join(lines) + "\n"


def report(
    results: Sequence[dict[str, Any]],
    out_dir: Path,
    title: str | None = None,
    paper: bool = True,
    note: str | None = None,
) -> dict:
    """Write ``scene_recovery.md``, ``scene_recovery.json`` and the figures into ``out_dir``;
    the paper's numbers beside ours only when ``paper`` (see :func:`markdown`)."""
    from assistron.experiments import figures

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(results)
    per_method = {
        get_method(m).label: {
            "completion_time": np.array(s["per_user"]["completion_time"]),
            "partial_success": np.array(s["per_user"]["partial_success"]),
            "active_share": {
                "joystick": s["joystick_share_mean"],
                "voice": s["voice_share_mean"],
            },
        }
        for m, s in summary["methods"].items()
    }
    figs = {}
    if per_method:
        figs["objective"] = str(
            figures.plot_objective_results(per_method, out_dir / "objective_results.png")
        )
    example = next((r for r in results if r["method"] == "assistron" and r["timeline"]["t"]), None)
    if example is not None:
        tl = example["timeline"]
        # experiments run the detector only when it can trigger: a trace with gaps is no trace
        p_it = [np.nan if v is None else v for v in tl["p_it"]]
        p_it = p_it if np.all(np.isfinite(p_it)) else None
        figs["mode_timeline"] = str(
            figures.plot_mode_timeline(
                tl["t"],
                tl["mode"],
                tl["prompt"],
                p_it=p_it,
                path=out_dir / "mode_timeline.png",
                title=f"Assistron, {example['user']} (seed {example['seed']}): mode and prompt",
            )
        )
    md = markdown(summary, title or "Scene recovery (simulated users)", paper, note)
    attribution = _attribution(results, out_dir, figs)
    if attribution is not None:
        md += "\n## Where each sub-task fails (experiments.attribution)\n\n" + attribution[1]
    (out_dir / "scene_recovery.md").write_text(md)
    payload = {
        "summary": summary,
        "figures": figs,
        "attribution": None if attribution is None else attribution[0],
    }
    write_json_atomic(out_dir / "scene_recovery.json", payload)
    return {"summary": summary, "markdown": md, "figures": figs}


def _attribution(results, out_dir: Path, figs: dict) -> tuple[dict, str] | None:
    """Failure causes and control numbers per method (None for results without a trace)."""
    from assistron.experiments import attribution

    try:
        att = attribution.summarize(results)
    except ValueError:  # results recorded before the per-tick trace existed
        return None
    labels = {m: get_method(m).label for m in att}
    if att:
        figs["attribution"] = str(attribution.plot(att, out_dir / "attribution.png", labels))
    compact = {m: {k: v for k, v in s.items() if k != "per_subtask"} for m, s in att.items()}
    return compact, attribution.markdown(att, labels)
