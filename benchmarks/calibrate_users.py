"""Calibrate the simulated population on the Direct joystick alone (docs/calibration.md).

The target is the paper's 17 novices on Direct teleoperation: 96.3% partial success,
305.9 s mean completion. Each candidate moves only the population's end points (the expert's
and the impaired user's speed, and the impaired user's delay / lag / noise / gain, with the
novice midpoint between them), runs 17 users (seed 100, all five sub-tasks, 7-minute cut) on
**Direct only**, and is scored against two targets set before the first run:

* partial success >= 90%;
* median completion time within 250-370 s (the paper's mean +/- 20%).

The choice: no candidate met both, so success came first: among the candidates that meet the
success target, the one whose median time is closest to 305.9 s, frozen in
``users/profiles.py`` before any other method ran with it. Every candidate, its changes and
its score are kept in the JSON. Nothing here looks at VLA or Assistron results.

    .venv/bin/python benchmarks/calibrate_users.py run E outputs/cal_direct_E [--workers 2]
    .venv/bin/python benchmarks/calibrate_users.py table A=outputs/cal_direct_A ...

``table`` reads finished sweeps and writes ``benchmarks/results/calibration.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
PAPER = {"partial_success": 0.963, "completion_time_s": 305.9}
TARGET = {"partial_success_min": 0.90, "completion_time_s": (250.0, 370.0)}
_IMPAIRED = {"reaction_delay_s": 0.6, "lag_tau_s": 0.4, "heading_noise_deg": 15.0, "gain": 0.9}

#: The candidates in the order they were run: (expert changes, impaired changes).
CANDIDATES: dict[str, tuple[dict, dict]] = {
    "A": ({"speed_fraction": 0.85}, {**_IMPAIRED, "speed_fraction": 0.4}),
    "B": ({"speed_fraction": 0.5}, {**_IMPAIRED, "speed_fraction": 0.25}),
    "C": ({"speed_fraction": 0.65}, {**_IMPAIRED, "speed_fraction": 0.3}),
    "D": ({"speed_fraction": 0.55}, {**_IMPAIRED, "speed_fraction": 0.28}),
    "E": ({"speed_fraction": 0.6}, {**_IMPAIRED, "speed_fraction": 0.25}),
    "F": ({"speed_fraction": 0.4}, {**_IMPAIRED, "speed_fraction": 0.25}),
    "G": (
        {"speed_fraction": 0.6, "plan_s": 4.0},
        {**_IMPAIRED, "speed_fraction": 0.25, "plan_s": 12.0},
    ),
    # time recalibration of issue 22 (docs/calibration.md): the spread compressed from the
    # fast end, so the median user slows down and the slowest do not lose more to the cut
    "H": ({"speed_fraction": 0.45}, {**_IMPAIRED, "speed_fraction": 0.25}),
    "J": ({"speed_fraction": 0.40}, {**_IMPAIRED, "speed_fraction": 0.28}),
    "K": ({"speed_fraction": 0.45}, {**_IMPAIRED, "speed_fraction": 0.30}),
}


def apply(name: str) -> None:
    """Set the population's end points (and midpoint) to candidate ``name`` in this process."""
    from assistron.users import profiles as P

    expert, impaired = CANDIDATES[name]
    P.PROFILES["expert"] = dataclasses.replace(P.PROFILES["expert"], **expert)
    P.PROFILES["impaired"] = dataclasses.replace(P.PROFILES["impaired"], **impaired)


def run(name: str, out: Path, workers: int) -> None:
    """Direct only, 17 users, seed 100 (each spec carries its drawn profile to the worker)."""
    from assistron.assembly.system import Models
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep
    from assistron.users.profiles import population

    apply(name)
    specs = specs_for(["direct"], population(17, seed=100), 100, ())
    run_sweep(specs, Models(), out, workers=workers)


def summarize(out: Path) -> dict:
    """Partial success, completion time and per-sub-task success of one finished sweep."""
    from assistron.experiments.harness import load_results

    rows = [r for r in load_results(out) if r["method"] == "direct"]
    if not rows:
        raise SystemExit(f"no Direct episodes in {out}: run the sweep first")
    ps = [r["partial_success"] for r in rows]
    ct = [r["completion_time"] for r in rows]
    subtasks: dict[str, list[float]] = {}
    for r in rows:
        for k, v in r["success"].items():
            subtasks.setdefault(k, []).append(float(v))
    lo, hi = TARGET["completion_time_s"]
    return {
        "users": len(rows),
        "partial_success": float(np.mean(ps)),
        "median_completion_time_s": float(np.median(ct)),
        "mean_completion_time_s": float(np.mean(ct)),
        "unfinished": int(sum(t >= 419.9 for t in ct)),  # not all five done (time = the cut)
        "subtask_success": {k: float(np.mean(v)) for k, v in subtasks.items()},
        "meets_success": bool(np.mean(ps) >= TARGET["partial_success_min"]),
        "meets_time": bool(lo <= np.median(ct) <= hi),
    }


def table(pairs: list[str]) -> dict:
    from assistron.util.machine import cpu_name

    rows = {}
    for pair in pairs:
        label, _, path = pair.partition("=")
        rows[label] = {"dir": path, "changes": CANDIDATES.get(label), **summarize(Path(path))}
    ok = {k: v for k, v in rows.items() if v["meets_success"] and k in CANDIDATES}
    chosen = min(ok, key=lambda k: abs(ok[k]["median_completion_time_s"] - 305.9), default=None)
    print(f"{'':10s} {'partial':>8s} {'median s':>9s} {'unfinished':>10s}  targets")
    for k, v in rows.items():
        flags = ("success" if v["meets_success"] else "-") + "/"
        flags += "time" if v["meets_time"] else "-"
        print(
            f"{k:10s} {v['partial_success']:8.3f} {v['median_completion_time_s']:9.1f} "
            f"{v['unfinished']:10d}  {flags}{'  <- chosen' if k == chosen else ''}"
        )
    return {
        "paper_direct": PAPER,
        "targets": TARGET,
        "candidates": rows,
        "chosen": chosen,
        "hardware": {"cpu": cpu_name(), "logical_cpus": os.cpu_count()},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("candidate", choices=sorted(CANDIDATES))
    r.add_argument("out", type=Path)
    r.add_argument("--workers", type=int, default=1)
    t = sub.add_parser("table")
    t.add_argument("pairs", nargs="+", help="LABEL=DIR of finished Direct sweeps")
    t.add_argument("--json", type=Path, default=ROOT / "benchmarks/results/calibration.json")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args.candidate, args.out, args.workers)
        return 0
    result = table(args.pairs)
    atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
