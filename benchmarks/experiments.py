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

from assistron.experiments import ablation, scene_recovery
from assistron.experiments.harness import DEFAULT_DETECTOR, DEFAULT_POLICY, load_results
from assistron.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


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
    scene = load_results(args.scene)
    if scene:
        rep = scene_recovery.report(scene, args.scene)
        out["scene_recovery"] = {"summary": rep["summary"], "n_episodes": len(scene)}
        print(rep["markdown"])
    blend = load_results(args.blending)
    if blend:
        rep = ablation.report(blend, args.blending)
        out["blending"] = {"summary": rep["summary"], "n_episodes": len(blend)}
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
