"""Collect finished experiment runs into ``benchmarks/results/experiments.json``.

    .venv/bin/python benchmarks/experiments.py [--scene outputs/experiments/scene_recovery]
                                               [--blending outputs/experiments/blending]

Reads the episode results that ``assistron experiment scene-recovery`` and ``... blending``
wrote (resumable sweeps), recomputes the paper's statistics and the smoothness table, prints
the markdown and writes one JSON beside the paper's numbers, with the machine named.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from assistron.assembly.system import DEFAULT_DETECTOR, DEFAULT_POLICY
from assistron.experiments import ablation, scene_recovery
from assistron.experiments.harness import (
    common_users,
    load_results,
)
from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _all_users(results: list[dict], kept: list[dict], group: str) -> dict:
    """Per-group means over every user that ran it (for groups with more users than kept)."""
    out: dict = {}
    for g in sorted({r[group] for r in results}):
        rows = [r for r in results if r[group] == g]
        if len(rows) > sum(r[group] == g for r in kept):
            out[g] = {
                "n": len(rows),
                "completion_time_mean": float(np.mean([r["completion_time"] for r in rows])),
                "partial_success_mean": float(np.mean([r["partial_success"] for r in rows])),
                "success_rate_per_subtask": {
                    k: float(np.mean([r["success"].get(k, False) for r in rows]))
                    for k in rows[0]["success"]
                },
            }
    return out


def _variant(rows: list[dict], base: list[dict]) -> dict:
    """Per-method means of a variant run and a paired Wilcoxon against the base run."""
    from scipy.stats import wilcoxon

    out: dict = {"methods": {}}
    for m in sorted({r["method"] for r in rows}):
        mine = {(r["user"], r["seed"]): r for r in rows if r["method"] == m}
        ref = {(r["user"], r["seed"]): r for r in base if r["method"] == m}
        users = sorted(set(mine) & set(ref))
        a = [ref[u]["partial_success"] for u in users]
        b = [mine[u]["partial_success"] for u in users]
        entry = {
            "n": len(users),
            "users": [u for u, _ in users],
            "partial_success_base": a,
            "partial_success_variant": b,
            "partial_success_mean_base": float(np.mean(a)) if a else None,
            "partial_success_mean_variant": float(np.mean(b)) if b else None,
            "completion_time_mean_variant": float(
                np.mean([mine[u]["completion_time"] for u in users])
            )
            if users
            else None,
            "joystick_share_mean_variant": float(
                np.mean([mine[u]["joystick_share"] for u in users])
            )
            if users
            else None,
        }
        if len(users) >= 2 and any(x != y for x, y in zip(a, b, strict=True)):
            w = wilcoxon(a, b)
            entry["wilcoxon_partial_success"] = {
                "statistic": float(w.statistic),
                "p": float(w.pvalue),
            }
        out["methods"][m] = entry
    return out


def _summary(kept: list[dict]) -> dict:
    """Means of one method's episodes (the same users in every method compared)."""
    return {
        "partial_success_mean": float(np.mean([r["partial_success"] for r in kept])),
        "completion_time_median": float(np.median([r["completion_time"] for r in kept])),
        "completion_time_mean": float(np.mean([r["completion_time"] for r in kept])),
        "active_share_mean": float(np.mean([r["joystick_share"] + r["voice_share"] for r in kept])),
        "success_rate_per_subtask": {
            k: float(np.mean([r["success"].get(k, False) for r in kept]))
            for k in kept[0]["success"]
        },
    }


def _timers(rung: dict, rows: list[dict], base: list[dict]) -> None:
    """Add Assistron with the arbitration timers (``rows``) to ``rung``, paired per user with
    the rung's Assistron under Algorithm 1 (``base``): one-sided Wilcoxon, timers > none."""
    from scipy.stats import wilcoxon

    mine = {r["user"]: r for r in rows if r["method"] == "assistron"}
    ref = {r["user"]: r for r in base if r["method"] == "assistron"}
    users = sorted(set(mine) & set(ref))
    if not users:
        return
    rung["methods"]["assistron_timers"] = {"n": len(users), **_summary([mine[u] for u in users])}
    a = [mine[u]["partial_success"] for u in users]
    b = [ref[u]["partial_success"] for u in users]
    if len(users) >= 5 and a != b:
        w = wilcoxon(a, b, alternative="greater")
        rung["timers_vs_algorithm1"] = {"statistic": float(w.statistic), "p": float(w.pvalue)}


def _rung(rows: list[dict], direct: list[dict]) -> dict:
    """One rung of the prior ladder: VLA alone and Assistron with this prior, Direct beside
    (same users), the targets' ratios and the paired tests."""
    from scipy.stats import wilcoxon

    by = {m: {r["user"]: r for r in rows if r["method"] == m} for m in ("vla", "assistron")}
    by["direct"] = {r["user"]: r for r in direct}
    users = sorted(set.intersection(*(set(v) for v in by.values()))) if all(by.values()) else []
    out: dict = {"users": len(users), "methods": {}}
    for m, rs in by.items():
        kept = [rs[u] for u in users]
        if kept:
            out["methods"][m] = _summary(kept)
    if len(users) >= 5 and {"vla", "assistron", "direct"} <= set(out["methods"]):
        a = [by["assistron"][u]["partial_success"] for u in users]
        v = [by["vla"][u]["partial_success"] for u in users]
        try:
            w = wilcoxon(a, v, alternative="greater")
            out["assistron_vs_vla"] = {"statistic": float(w.statistic), "p": float(w.pvalue)}
        except ValueError as exc:  # all differences zero
            out["assistron_vs_vla"] = {"error": str(exc)}
        d, m = out["methods"]["direct"], out["methods"]["assistron"]
        out["assistron_over_direct"] = {
            "partial_success_ratio": m["partial_success_mean"]
            / max(d["partial_success_mean"], 1e-9),
            "completion_time_ratio": m["completion_time_median"] / d["completion_time_median"],
        }
    return out


def _ladder_figure(out: dict, path: Path) -> None:
    """Partial success per prior: VLA alone and Assistron beside Direct (same users)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rungs = {"a": out.get("ladder_a")} | out.get("ladder", {})
    rungs = {k: v for k, v in rungs.items() if v and v.get("methods")}
    if not rungs:
        return
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    labels = list(rungs)
    series = [
        ("vla", "VLA alone"),
        ("assistron", "Assistron (Algorithm 1)"),
        ("assistron_timers", "Assistron (1 s hold, 2 s cooldown)"),
    ]
    width = 0.8 / len(series)
    for i, (key, name) in enumerate(series):
        ys = [rungs[r]["methods"].get(key, {}).get("partial_success_mean", np.nan) for r in labels]
        ax.bar(np.arange(len(labels)) + (i - 1) * width, ys, width, label=name)
    direct = next(iter(rungs.values()))["methods"]["direct"]["partial_success_mean"]
    ax.axhline(direct, color="k", ls="--", lw=1, label=f"Direct joystick ({direct:.0%})")
    names = {"a": "(a) vision v2", "b": "(b) vision v3", "c": "(c) state prior\n(upper bound)"}
    ax.set_xticks(np.arange(len(labels)), [names.get(r, r) for r in labels])
    ax.set_ylabel("partial success (17 users)")
    ax.set_ylim(0, 1.3)
    ax.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.legend(fontsize=7, loc="upper center", ncol=2)
    ax.set_title("Scene recovery across a ladder of prior quality", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def _keep_previous_blending(out: dict, path: Path) -> None:
    """No blending sweep here: keep the blending/smoothness results already in ``path``, saying
    where they came from (they are not recomputed, so they may predate this run's users)."""
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    keys = [k for k in ("blending", "blending_all_users", "smoothness") if k in old]
    if keys:
        out.update({k: old[k] for k in keys})
        out["blending_provenance"] = old.get("blending_provenance") or (
            "kept from the previous experiments.json (its protocol: "
            f"{old.get('protocol', 'not recorded')}); not recomputed in this run"
        )
        print(f"blending: no episodes in this run; kept {', '.join(keys)} from {path}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", type=Path, default=ROOT / "outputs/experiments/scene_recovery")
    p.add_argument("--blending", type=Path, default=ROOT / "outputs/experiments/blending")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/experiments.json")
    p.add_argument("--protocol", default="", help="one line on users, seeds, cut (kept in JSON)")
    p.add_argument(
        "--rung",
        action="append",
        default=[],
        metavar="LABEL=DIR",
        help="a rung of the prior ladder: a sweep folder with VLA and Assistron on "
        "one prior; Direct comes from --scene (same users)",
    )
    p.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="LABEL=DIR",
        help="a scene-recovery variant run (e.g. --sigma-u) to compare per user with "
        "the same method in --scene (paired Wilcoxon)",
    )
    p.add_argument(
        "--rung-timers",
        action="append",
        default=[],
        metavar="LABEL=DIR",
        help="Assistron with the arbitration timers on rung LABEL ('a' = the "
        "--scene prior), paired with that rung's Algorithm-1 run",
    )
    args = p.parse_args(argv)
    out: dict = {"hardware": {"cpu": cpu_name(), "logical_cpus": os.cpu_count()}}
    if args.protocol:
        out["protocol"] = args.protocol
    out["models"] = {
        name: {"path": str(path.relative_to(ROOT)), "sha256": _sha256(path)}
        for name, path in (("policy", DEFAULT_POLICY), ("detector", DEFAULT_DETECTOR))
        if path.is_file()
    }
    scene_all = load_results(args.scene)
    scene = common_users(scene_all, "method")
    if scene:
        rep = scene_recovery.report(scene, args.scene)
        out["scene_recovery"] = {"summary": rep["summary"], "n_episodes": len(scene)}
        out["scene_recovery_all_users"] = _all_users(scene_all, scene, "method")
        print(rep["markdown"])
    for spec in args.variant:
        label, _, folder = spec.partition("=")
        out.setdefault("variants", {})[label] = _variant(load_results(Path(folder)), scene_all)
        print(f"{label}: {json.dumps(out['variants'][label]['methods'])}")
    direct = [r for r in scene_all if r["method"] == "direct"]
    for spec in args.rung:
        label, _, folder = spec.partition("=")
        rows = load_results(Path(folder))
        out.setdefault("ladder", {})[label] = _rung(rows, direct)
        att = scene_recovery._attribution(rows, Path(folder), {})
        out["ladder"][label]["attribution"] = None if att is None else att[0]
        print(f"ladder {label}: {json.dumps(out['ladder'][label]['methods'])}")
    rung_rows = {
        label.partition("=")[0]: load_results(Path(label.partition("=")[2])) for label in args.rung
    }
    if direct:
        out["ladder_a"] = _rung([r for r in scene_all if r["method"] != "direct"], direct)
        rung_rows["a"] = scene_all
    for spec in args.rung_timers:
        label, _, folder = spec.partition("=")
        rung = out["ladder_a"] if label == "a" else out.get("ladder", {}).get(label)
        if rung is None:
            raise SystemExit(
                f"--rung-timers {label}=...: no rung {label!r}; give --rung {label}=DIR"
            )
        _timers(rung, load_results(Path(folder)), rung_rows[label])
    _ladder_figure(out, args.out.parent / "prior_ladder.png")
    blend_all = load_results(args.blending)
    blend = common_users(blend_all, "blending")
    if blend:
        rep = ablation.report(blend, args.blending)
        out["blending"] = {"summary": rep["summary"], "n_episodes": len(blend)}
        out["blending_all_users"] = _all_users(blend_all, blend, "blending")
        out["smoothness"] = rep["smoothness"]
        print(rep["markdown"])
    else:
        _keep_previous_blending(out, args.out)
    if not scene and not blend:
        print("no finished episodes found; run `assistron experiment ...` first", file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=1, default=float))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
