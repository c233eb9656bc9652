"""Blending ablation (paper Sec. 5.2) and the smoothness comparison (Appendix).

Grape into the drawer with the prompt "open the drawer, and put the grape in the drawer"; the
robot moves only while the user commands (``method="assist_only"``), through one of the
blendings: Direct (execute u), Linear, Posterior (Assistron), Diffusion assistance. Completion
time and trajectory length, Kruskal-Wallis then pairwise Mann-Whitney U with two-stage
Benjamini-Hochberg. The chunks produced under Posterior and Diffusion feed the smoothness
table (velocity / acceleration / jerk RMS, inter-chunk jump; two-sided Mann-Whitney U).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistron.control.blenders import get_blender
from assistron.experiments import stats
from assistron.experiments.harness import write_json_atomic

BLENDINGS = ("direct", "linear", "posterior", "diffusion")
"""The paper's order of the blendings (each a registered :mod:`assistron.control.blenders` name)."""
PROMPT = "open the drawer, and put the grape in the drawer"
SUBTASKS = ("grape_in_drawer",)
PAPER_SMOOTHNESS = {"vel_rms": 1.4, "acc_rms": 4.1, "jerk_rms": 6.7, "jump": 2.9}


def _label(blending: str) -> str:
    return get_blender(blending).label


def summarize(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-blending completion time / trajectory length and the paper's statistics."""
    groups: dict[str, dict[str, list[float]]] = {}
    for r in results:
        g = groups.setdefault(
            r["blending"], {"completion_time": [], "trajectory_length": [], "partial_success": []}
        )
        for k in g:
            g[k].append(float(r[k]))
    order = [b for b in BLENDINGS if b in groups] + [b for b in groups if b not in BLENDINGS]
    summary: dict[str, Any] = {"blendings": {}, "tests": {}}
    for b in order:
        g = groups[b]
        summary["blendings"][b] = {
            "n": len(g["completion_time"]),
            **{f"{k}_mean": float(np.mean(v)) for k, v in g.items()},
            **{f"{k}_median": float(np.median(v)) for k, v in g.items()},
            "per_episode": g,
        }
    if len(order) >= 2:
        for key in ("completion_time", "trajectory_length"):
            data = {_label(b): groups[b][key] for b in order}
            try:
                cmp = stats.compare_methods(data, posthoc="mannwhitney", metric=key)
                summary["tests"][key] = {"table": cmp.table, "markdown": cmp.markdown}
            except ValueError as exc:
                summary["tests"][key] = {"error": str(exc)}
    return summary


def smoothness(results: Sequence[dict[str, Any]], n_exec: int | None = None) -> dict[str, Any]:
    """The Appendix table: Diffusion assistance vs Posterior chunks (first 7 dims, rad/s)."""
    from assistron.experiments.smoothness import smoothness_table

    chunks: dict[str, list] = {"diffusion": [], "posterior": []}
    episodes: dict[str, list] = {"diffusion": [], "posterior": []}
    for r in results:
        if r["blending"] in chunks:
            chunks[r["blending"]] += r["chunks"]
            episodes[r["blending"]] += [r["key"]] * len(r["chunks"])
    if min(len(c) for c in chunks.values()) < 2:
        return {"error": "fewer than 2 chunks for one of the methods; run the ablation first"}
    table = smoothness_table(
        chunks["diffusion"],
        chunks["posterior"],
        names=("Diff. Assist", "Ours"),
        n_exec=n_exec,
        episode_a=episodes["diffusion"],
        episode_b=episodes["posterior"],
    )
    return {
        "n_chunks": {k: len(v) for k, v in chunks.items()},
        "rows": [row.__dict__ for row in table.rows],
        "markdown": table.markdown,
        "paper_ratios": PAPER_SMOOTHNESS,
    }


def report(results: Sequence[dict[str, Any]], out_dir: Path, n_exec: int | None = None) -> dict:
    """Write ``blending.md``/``.json``, ``smoothness.md`` and the blending figure."""
    from assistron.experiments import figures

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(results)
    smooth = smoothness(results, n_exec)
    figs = {}
    if len(summary["blendings"]) >= 2:
        data = {
            _label(b): {k: s["per_episode"][k] for k in ("completion_time", "trajectory_length")}
            for b, s in summary["blendings"].items()
        }
        figs["blending"] = str(figures.plot_blending(data, path=out_dir / "blending.png"))
    lines = [
        "# Blending ablation (simulated users)",
        "",
        f'Prompt: "{PROMPT}"; the robot moves only while the user commands.',
        "",
        "| blending | n | completion time s (mean / median) | trajectory length m "
        "(mean / median) | success |",
        "|---|---|---|---|---|",
    ]
    for b, s in summary["blendings"].items():
        lines.append(
            f"| {_label(b)} | {s['n']} | {s['completion_time_mean']:.1f} / "
            f"{s['completion_time_median']:.1f} | {s['trajectory_length_mean']:.2f} / "
            f"{s['trajectory_length_median']:.2f} | {s['partial_success_mean']:.0%} |"
        )
    for key, t in summary["tests"].items():
        if "markdown" in t:
            lines += [
                "",
                f"**{key}** (Kruskal-Wallis, then Mann-Whitney U, two-stage BH):",
                "",
                t["markdown"],
            ]
    if "markdown" in smooth:
        lines += [
            "",
            "## Smoothness (Appendix table): diffusion assistance vs posterior",
            "",
            smooth["markdown"],
            "",
            "Paper ratios: velocity 1.4x, acceleration 4.1x, jerk 6.7x, jump 2.9x.",
        ]
    md = "\n".join(lines) + "\n"
    (out_dir / "blending.md").write_text(md)
    write_json_atomic(
        out_dir / "blending.json", {"summary": summary, "smoothness": smooth, "figures": figs}
    )
    return {"summary": summary, "smoothness": smooth, "markdown": md, "figures": figs}
