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

from assistron.experiments import ablation, scene_recovery
from assistron.experiments.harness import (
    DEFAULT_DETECTOR,
    DEFAULT_POLICY,
    common_users,
    load_results,
)
from assistron.machine import cpu_name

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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", type=Path, default=ROOT / "outputs/experiments/scene_recovery")
    p.add_argument("--blending", type=Path, default=ROOT / "outputs/experiments/blending")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/experiments.json")
    p.add_argument("--protocol", default="", help="one line on users, seeds, cut (kept in JSON)")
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
    blend_all = load_results(args.blending)
    blend = common_users(blend_all, "blending")
    if blend:
        rep = ablation.report(blend, args.blending)
        out["blending"] = {"summary": rep["summary"], "n_episodes": len(blend)}
        out["blending_all_users"] = _all_users(blend_all, blend, "blending")
        out["smoothness"] = rep["smoothness"]
        print(rep["markdown"])
    if len(out) == 1:
        print("no finished episodes found; run `assistron experiment ...` first", file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
