"""Experiment throughput: simulated ticks per core-second, today's path and the new one side by
side, and the wall time of one 17-user condition with 2 workers (issue 28).

    .venv/bin/python benchmarks/throughput.py [--users 9] [--seconds 60] [--rounds 2]
        [--methods direct,vla,assistron,paper_regime] [--condition new|none]
        [--baseline REV] [--fresh]

Paths, each cell (method x path x round) in a fresh process with one torch thread:

* ``today``: the code at ``--baseline`` (default: where this branch left main), unpacked with
  ``git archive`` into a cache folder: every episode alone, cameras at 224 pixels;
* ``solitary``: this code with ``lockstep=1`` and ``render_at="full"`` (the old path in the new
  code: only the bit-for-bit changes, e.g. the warning count, differ from ``today``);
* ``new``: this code as the experiments run it: the episodes in one lockstep group, cameras at
  the consumers' sizes (render scale 2);
* ``new_x1``: ``new`` with render scale 1 (each camera exactly at its consumers' size: the
  policy's 64 px, the detector's 96; methods with a camera-reading model only).

Each cell runs the same ``--users`` episodes of ``--seconds`` each (users of the seeded
17-user population, scene seed 100 + i, all five sub-tasks), after a 1-second warm-up episode
that loads the models; ticks per core-second = simulated ticks / CPU seconds of the process
(every thread: MuJoCo's GL renderer, torch). Rounds alternate the paths, so load from others
falls on both. The condition: ``run_sweep`` of 17 Assistron users, full 420 s episodes, 2
workers, the default lockstep groups (9 + 8), wall time.

Resumable: each finished cell is kept in ``benchmarks/results/throughput.partial.json`` (and
skipped when run again); ``--fresh`` starts over. Writes ``benchmarks/results/throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
CACHE = Path(os.environ.get("ASSISTRON_BASELINE_CACHE", "/tmp/assistron-baseline"))
PATHS = ("today", "solitary", "new", "new_x1")
CAMERA_PATHS = ("new_x1",)  # only for methods whose models read cameras
POLICIES = {"direct": None, "vla": None, "assistron": None, "paper_regime": "paper_regime"}
METHOD_OF = {"paper_regime": "assistron"}


def uptime() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "unknown"


# ----------------------------------------------------------------------------- one cell
def run_cell(method: str, path: str, users: int, seconds: float) -> dict[str, Any]:
    """One cell in this process (``--cell``): the episodes, their ticks and CPU time."""
    import torch

    torch.set_num_threads(1)
    from dataclasses import replace

    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, run_episode
    from assistron.users.profiles import population

    people = population(17, seed=100)
    models = Models(policy=POLICIES[method])
    name = METHOD_OF.get(method, method)
    specs = [EpisodeSpec(name, people[i], 100 + i, time_limit_s=seconds) for i in range(users)]
    run_episode(replace(specs[0], time_limit_s=1.0), models)  # warm-up: models, GL, encoder
    stats: dict[str, list[int]] = {}
    c0, w0 = time.process_time(), time.perf_counter()
    if path.startswith("new"):
        from assistron.experiments.lockstep import run_lockstep

        if path == "new_x1":
            specs = [replace(s, render_scale=1.0) for s in specs]
        results = run_lockstep(specs, models, stats=stats)
    else:
        if path == "solitary":
            specs = [replace(s, render_at="full") for s in specs]
        results = [run_episode(s, models) for s in specs]
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    for r in results:
        if isinstance(r, BaseException):
            raise r
    ticks = sum(len(r.timeline["t"]) for r in results)
    return {
        "ticks": ticks,
        "cpu_s": cpu,
        "wall_s": wall,
        "ticks_per_core_s": ticks / cpu,
        "ms_per_tick_cpu": 1e3 * cpu / ticks,
        "partial_success": [r.partial_success for r in results],
        "batch_sizes": {k: _mean(v) for k, v in stats.items()},
        "batched_calls": {k: len(v) for k, v in stats.items()},
    }


def _mean(xs: list[int]) -> float:
    return sum(xs) / len(xs) if xs else 0.0


def baseline_src(rev: str) -> Path:
    """``src`` of revision ``rev`` (``git archive``, read-only on the repository), cached."""
    sha = subprocess.run(
        ["git", "rev-parse", rev], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.strip()
    folder = CACHE / sha
    if not (folder / "src" / "assistron" / "__init__.py").exists():
        folder.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "archive", sha, "src"], cwd=ROOT, check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder / "src"


def cell_in_subprocess(method: str, path: str, args: argparse.Namespace) -> dict[str, Any]:
    """:func:`run_cell` in a fresh process: today's path imports the baseline's code."""
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    src = baseline_src(args.baseline) if path == "today" else ROOT / "src"
    env["PYTHONPATH"] = str(src)
    cmd = [sys.executable, __file__, "--cell", method, path, str(args.users), str(args.seconds)]
    before = uptime()
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    cell = json.loads(out.strip().splitlines()[-1])
    cell.update(load_before=before, load_after=uptime(), code=str(src))
    return cell


# ----------------------------------------------------------------------------- condition
def run_condition(args: argparse.Namespace) -> dict[str, Any]:
    """17 Assistron users, 420 s, 2 workers, default lockstep: wall time (in a subprocess)."""
    import tempfile

    code = (
        "import json,sys,time,tempfile;"
        "from assistron.experiments.harness import specs_for;"
        "from assistron.experiments.sweep import run_sweep;"
        "from assistron.assembly.system import Models;"
        "from assistron.users.profiles import population;"
        "specs=specs_for(['assistron'],population(17,seed=100),100);"
        "t=time.perf_counter();"
        f"r=run_sweep(specs,Models(),sys.argv[1],workers=2,progress=False,lockstep={args.lockstep});"
        "w=time.perf_counter()-t;"
        "print(json.dumps({'wall_s':w,'episodes':len(r),"
        "'ticks':sum(len(x['timeline']['t']) for x in r),"
        "'partial_success_mean':sum(x['partial_success'] for x in r)/len(r)}))"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MUJOCO_GL="egl")
    before = uptime()
    with tempfile.TemporaryDirectory() as out:
        run = subprocess.run(
            [sys.executable, "-c", code, out], env=env, check=True, capture_output=True, text=True
        )
    result = json.loads(run.stdout.strip().splitlines()[-1])
    result.update(load_before=before, load_after=uptime(), workers=2, lockstep=args.lockstep)
    return result


# ----------------------------------------------------------------------------- the run
def summarize(cells: dict[str, dict], methods: list[str]) -> dict[str, Any]:
    """Per method and path: the median ticks per core-second over rounds, and the ratios to
    today's path (round by round, then the median)."""
    import statistics

    table: dict[str, Any] = {}
    for m in methods:
        row: dict[str, Any] = {}
        rounds = sorted({k.split("|")[2] for k in cells if k.startswith(f"{m}|")})
        for p in PATHS:
            rates = [
                cells[f"{m}|{p}|{r}"]["ticks_per_core_s"] for r in rounds if f"{m}|{p}|{r}" in cells
            ]
            row[p] = statistics.median(rates) if rates else None
        for p in PATHS[1:]:
            ratios = [
                cells[f"{m}|{p}|{r}"]["ticks_per_core_s"]
                / cells[f"{m}|today|{r}"]["ticks_per_core_s"]
                for r in rounds
                if f"{m}|{p}|{r}" in cells and f"{m}|today|{r}" in cells
            ]
            row[f"{p}_over_today"] = statistics.median(ratios) if ratios else None
            row[f"{p}_over_today_per_round"] = ratios
        table[m] = row
    return table


def print_table(table: dict[str, Any]) -> None:
    head = " ".join(f"{p:>9s}" for p in PATHS)
    print(f"\n{'method':14s} {head}   new/today  (simulated ticks per core-second)")
    for m, row in table.items():
        vals = [f"{row[p]:9.1f}" if row[p] else f"{'-':>9s}" for p in PATHS]
        ratio = row["new_over_today"]
        print(f"{m:14s} {' '.join(vals)}   {ratio:.2f}x" if ratio else f"{m:14s} {' '.join(vals)}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--cell":
        method, path, users, seconds = argv[1], argv[2], int(argv[3]), float(argv[4])
        print(json.dumps(run_cell(method, path, users, seconds)))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--users", type=int, default=9, help="episodes per cell (a group)")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated s per episode")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--methods", default="direct,vla,assistron,paper_regime")
    parser.add_argument("--paths", default=",".join(PATHS))
    parser.add_argument("--condition", choices=("new", "none"), default="new")
    parser.add_argument("--lockstep", type=int, default=16, help="the condition's groups")
    parser.add_argument("--baseline", default=None, help="today's code (default: merge-base)")
    parser.add_argument("--fresh", action="store_true", help="discard the partial results")
    parser.add_argument("--out", type=Path, default=RESULTS / "throughput.json")
    args = parser.parse_args(argv)
    if args.baseline is None:
        args.baseline = subprocess.run(
            ["git", "merge-base", "HEAD", "main"],
            cwd=ROOT,
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    partial = args.out.with_suffix(".partial.json")
    state = {} if args.fresh or not partial.exists() else json.loads(partial.read_text())
    cells = state.setdefault("cells", {})
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    paths = [p.strip() for p in args.paths.split(",") if p.strip()]
    from tqdm import tqdm

    todo = [
        (m, p, r)
        for r in range(args.rounds)
        for m in methods
        for p in (paths if r % 2 == 0 else paths[::-1])
        if not (p in CAMERA_PATHS and m in ("direct", "paper_regime"))
    ]
    for m, p, r in tqdm(todo, desc="cells", unit="cell"):
        key = f"{m}|{p}|{r}"
        if key in cells:
            continue
        cells[key] = cell_in_subprocess(m, p, args)
        rate, load = cells[key]["ticks_per_core_s"], cells[key]["load_before"]
        tqdm.write(f"{key}: {rate:.1f} ticks per core-s (load {load})")
        atomic_write_text(partial, json.dumps(state, indent=1))
    if args.condition == "new" and "condition" not in state:
        print("the 17-user condition (2 workers, 420 s episodes) ...", flush=True)
        state["condition"] = run_condition(args)
        atomic_write_text(partial, json.dumps(state, indent=1))
    write(args, state, methods)
    return 0


def write(args: argparse.Namespace, state: dict[str, Any], methods: list[str]) -> None:
    import torch

    from assistron.util.machine import cpu_name

    table = summarize(state["cells"], methods)
    print_table(table)
    if "condition" in state:
        c = state["condition"]
        print(f"\n17-user Assistron condition, 2 workers: {c['wall_s'] / 60:.1f} min wall")
    result = {
        "machine": {
            "cpu": cpu_name(),
            "logical_cpus": os.cpu_count(),
            "torch": torch.__version__,
            "torch_threads_per_process": 1,
            "load_average_at_write": uptime(),
        },
        "protocol": {
            "users_per_cell": args.users,
            "seconds_per_episode": args.seconds,
            "rounds": args.rounds,
            "baseline": args.baseline,
            "paths": {
                "today": "the baseline's code: each episode alone, cameras at 224 px",
                "solitary": "this code, lockstep=1, render_at=full",
                "new": "this code: one lockstep group, cameras at the consumers' sizes (x2)",
                "new_x1": "new, cameras exactly at the consumers' sizes (render scale 1)",
            },
            "metric": "simulated ticks / CPU seconds of the process (all threads)",
        },
        "ticks_per_core_second": table,
        "condition_17_users": state.get("condition"),
        "cells": state["cells"],
        "targets": {"assistron_ratio": 4.0, "direct_ratio": 2.0, "condition_wall_min": 5.0},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
