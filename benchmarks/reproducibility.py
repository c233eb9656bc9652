"""How reproducible one simulated episode is: the same population run unperturbed and with
each episode's start joints nudged by 1e-9 rad (``--perturb``), the size of a last-bit
difference such as another CPU's float32 kernels (torch) make.

Direct is torch-free, so on one machine it is bit-exact run to run; a 1e-9 nudge stands in
for what another CPU does to a torch method, and the simulation's chaos decides how far the
outcome moves. Per episode: did partial success or the completion time change; per population:
the means and a paired Wilcoxon test of unperturbed vs perturbed (the question a reader of a
result table asks: is a difference between two runs of the same code larger than this?).

    .venv/bin/python benchmarks/reproducibility.py [--users 17] [--seed 100] [--workers 2]

writes ``benchmarks/results/reproducibility.json``; the episodes go to
``outputs/reproducibility/`` (resumable).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
NUDGES = (0.0, 1e-9, 2e-9)  # 2e-9: a second, independent draw of the same size


def _run(method: str, users: int, seed: int, workers: int, out: Path) -> dict[float, list]:
    from assistron.assembly.system import Models
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep
    from assistron.users.profiles import population

    pop = population(users, seed=seed)
    runs = {}
    for rad in NUDGES:
        specs = specs_for([method], pop, seed, perturb_rad=rad)
        results = run_sweep(specs, Models(), out / f"{method}_{rad:g}", workers=workers)
        runs[rad] = sorted(results, key=lambda r: r["user"])
    return runs


def _compare(base: list[dict], other: list[dict]) -> dict:
    from scipy.stats import wilcoxon

    pairs = list(zip(base, other, strict=True))
    ps = np.array([[b["partial_success"], o["partial_success"]] for b, o in pairs])
    ts = np.array([[b["completion_time"], o["completion_time"]] for b, o in pairs])
    changed = [
        b["user"]
        for b, o in pairs
        if b["success"] != o["success"] or abs(b["completion_time"] - o["completion_time"]) > 1.0
    ]
    subtasks = [b["user"] for b, o in pairs if b["success"] != o["success"]]
    diff = ps[:, 1] - ps[:, 0]
    p = float(wilcoxon(ps[:, 0], ps[:, 1]).pvalue) if np.any(diff != 0) else 1.0
    return {
        "episodes": len(base),
        "episodes_whose_outcome_changed": len(changed),
        "users_changed": changed,
        "episodes_whose_subtask_outcomes_changed": len(subtasks),
        "subtask_outcomes_changed": sum(
            b["success"][k] != o["success"][k] for b, o in pairs for k in b["success"]
        ),
        "partial_success_mean": [float(ps[:, 0].mean()), float(ps[:, 1].mean())],
        "partial_success_max_abs_diff": float(np.abs(diff).max()),
        "completion_time_median_s": [float(np.median(ts[:, 0])), float(np.median(ts[:, 1]))],
        "completion_time_max_abs_diff_s": float(np.abs(ts[:, 1] - ts[:, 0]).max()),
        "wilcoxon_p_partial_success": p,
    }


def main(argv: list[str] | None = None) -> int:
    from assistron.util.machine import cpu_name

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="direct")
    ap.add_argument("--users", type=int, default=17)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "reproducibility")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks/results/reproducibility.json")
    args = ap.parse_args(argv)
    load0, t0 = os.getloadavg(), time.monotonic()
    runs = _run(args.method, args.users, args.seed, args.workers, args.out)
    base = runs[0.0]
    doc = {
        "what": __doc__.split("\n\n")[0],
        "hardware": {"cpu": cpu_name(), "load_average_at_start": load0},
        "note": "simulated outcomes do not depend on the load; only the wall time would",
        "protocol": {"method": args.method, "users": args.users, "seed": args.seed},
        "comparisons": {f"perturb {rad:g} rad": _compare(base, runs[rad]) for rad in NUDGES[1:]},
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(doc, indent=1) + "\n")
    print(
        f"{'comparison':22} {'changed':>8} {'sub-tasks':>9} {'mean PS':>15} {'max |dPS|':>10} "
        f"{'Wilcoxon p':>10}"
    )
    for name, c in doc["comparisons"].items():
        mean = f"{c['partial_success_mean'][0]:.3f}/{c['partial_success_mean'][1]:.3f}"
        print(
            f"{name:22} {c['episodes_whose_outcome_changed']:>3}/{c['episodes']:<4} "
            f"{c['subtask_outcomes_changed']:>9} {mean:>15} "
            f"{c['partial_success_max_abs_diff']:>10.2f} {c['wilcoxon_p_partial_success']:>10.3f}"
        )
    print(f"wrote {args.json} ({time.monotonic() - t0:.0f} s; episodes resume from {args.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
