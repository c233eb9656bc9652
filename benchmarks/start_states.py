"""Start states "from where people leave it" (issue 22): capture, freeze, score a prior.

    # 1. scene-recovery episodes of the calibration population, states captured every second
    .venv/bin/python benchmarks/start_states.py capture --methods direct,assistron \
        --users 17 --seed 100 --out outputs/r0/scene --workers 2
    # 2. freeze a stratified sample as the shipped data set
    .venv/bin/python benchmarks/start_states.py freeze outputs/r0/scene
    # 3. score a prior alone from every frozen state (adds LABEL to the results JSON)
    .venv/bin/python benchmarks/start_states.py score --policy state: --label c

``capture`` writes the same episode files as ``assistron experiment scene-recovery`` (same
loop, users and seeds), so the folder is also a scene-recovery run. ``score`` prints a table
per sub-task (reached, succeeded, median time to success) and writes
``benchmarks/results/start_states.json`` (one entry per label, the machine named).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks/results/start_states.json"


def capture(args: argparse.Namespace) -> int:
    from assistron.assembly.system import Models
    from assistron.experiments import start_states as SS
    from assistron.experiments.harness import specs_for
    from assistron.users.profiles import population

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    users = population(args.users, seed=args.seed)
    specs = specs_for(
        methods,
        users,
        args.seed,
        (),
        assist_hold_s=args.assist_hold,
        handover_cooldown_s=args.handover_cooldown,
    )
    models = Models.resolve(args.policy, None)
    t0 = time.time()
    rows = SS.run_capture_sweep(specs, models, args.out, workers=args.workers, every_s=args.every)
    print(f"{len(rows)} episodes in {args.out} ({time.time() - t0:.0f} s)")
    return 0


def freeze(args: argparse.Namespace) -> int:
    from assistron.experiments import start_states as SS

    cands = SS.load_candidates(args.folders)
    chosen = SS.select(cands, per_cell=args.per_cell, seed=args.seed, min_into_s=args.min_into)
    SS.save_dataset(chosen, args.out)
    cells: dict[tuple[str, str], list[int]] = {}
    for s in chosen:
        c = cells.setdefault((s.method, s.subtask), [0, 0])
        c[0] += 1
        c[1] += int(s.holding)
    print(f"{len(chosen)} of {len(cands)} captured states frozen into {args.out}")
    for (m, st), (n, h) in sorted(cells.items()):
        print(f"  {m:10s} {st:24s} {n:3d} states, {h:2d} with the object in the fingers")
    return 0


def score(args: argparse.Namespace) -> int:
    from assistron.experiments import start_states as SS
    from assistron.policies.registry import make_policy
    from assistron.util.machine import cpu_name

    states = SS.load_dataset(args.states)
    policy = make_policy(args.policy)
    t0 = time.time()
    rep = SS.score_prior(policy, states, time_s=args.time, seed=args.noise_seed)
    wall = time.time() - t0
    print(
        f"\n{args.label}: {args.policy} alone from {len(states)} start states, {args.time:g} s each"
    )
    print(f"{'sub-task':24s} {'n':>3s} {'reached':>8s} {'success':>8s} {'median s':>9s}  failures")
    for name, s in {**rep["per_subtask"], "all": rep["overall"]}.items():
        t = s["median_time_to_success_s"]
        print(
            f"{name:24s} {s['n']:3d} {s['reached']:8.0%} {s['success']:8.0%} "
            f"{'-' if t is None else f'{t:.1f}':>9s}  {s['failures']}"
        )
    results = json.loads(args.json.read_text()) if args.json.is_file() else {}
    results.setdefault("priors", {})[args.label] = {
        "policy": args.policy,
        "dataset": str(Path(args.states or SS.DATASET).name),
        "wall_s": round(wall, 1),
        **{k: v for k, v in rep.items() if k != "outcomes"},
        "outcomes": rep["outcomes"],
    }
    results["hardware"] = {
        "cpu": cpu_name(),
        "logical_cpus": os.cpu_count(),
        "load_average_at_end": os.getloadavg(),
    }
    atomic_write_text(args.json, json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("--methods", default="direct,assistron")
    c.add_argument("--users", type=int, default=17)
    c.add_argument("--seed", type=int, default=100)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--policy", default=None)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--every", type=float, default=1.0, help="seconds between captured states")
    c.add_argument("--assist-hold", type=float, default=1.0)
    c.add_argument("--handover-cooldown", type=float, default=2.0)
    c.set_defaults(func=capture)
    f = sub.add_parser("freeze")
    f.add_argument("folders", nargs="+", type=Path)
    f.add_argument("--per-cell", type=int, default=12)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--min-into", type=float, default=1.0)
    f.add_argument("--out", type=Path, default=None)
    f.set_defaults(func=freeze)
    s = sub.add_parser("score")
    s.add_argument("--policy", required=True)
    s.add_argument("--label", required=True)
    s.add_argument("--states", type=Path, default=None, help="default: the shipped data set")
    s.add_argument("--time", type=float, default=30.0)
    s.add_argument("--noise-seed", type=int, default=0)
    s.add_argument("--json", type=Path, default=RESULTS)
    s.set_defaults(func=score)
    args = ap.parse_args(argv)
    if args.cmd == "freeze" and args.out is None:
        from assistron.experiments.start_states import DATASET

        args.out = DATASET
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
