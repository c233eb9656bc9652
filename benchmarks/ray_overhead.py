"""Overhead of the Ray backend against the local process pool, same sweep, side by side.

    nice .venv/bin/python benchmarks/ray_overhead.py [--rounds 3] [--episodes 6] [--workers 2]

The sweep: ``--episodes`` short Direct episodes (a seeded population, the drawer only, 25 s cut),
``--workers`` workers. Each round runs, in alternating order:

* ``local``: ``run_sweep(backend="local")``, the spawn process pool (it starts and imports its
  workers every sweep);
* ``ray``: ``run_sweep(backend="ray")`` from nothing, as the CLI does: local ``ray.init``
  (``num_cpus=workers``), the sweep on fresh workers, ``ray.shutdown``;
* ``ray_warm``: a second sweep in a running Ray session whose workers already ran one (the
  steady state on a cluster that stays up).

Ray's start-up (``ray.init``) and shutdown are also timed alone. Overhead per episode =
(median Ray wall - median local wall) / episodes, also per round (the pair run back to back).
Every run writes to a fresh folder; the results of the backends are checked equal. Writes
``benchmarks/results/ray_overhead.json`` with the CPU, the load average around each run and
the spread over rounds: the machine may be shared, hence the alternation.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "ray_overhead.json"


def _specs(episodes: int):
    from assistron.experiments.harness import specs_for
    from assistron.users.profiles import population

    users = population(episodes, seed=0)
    return specs_for(["direct"], users, seed=0, subtasks=("open_drawer",), time_limit_s=25.0)


def _episodes(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "episodes").glob("*.json"))}


def _timed(fn) -> tuple[float, dict]:
    load0 = os.getloadavg()[0]
    t = time.perf_counter()
    fn()
    wall = time.perf_counter() - t
    return wall, {"load1_before": round(load0, 2), "load1_after": round(os.getloadavg()[0], 2)}


def _stats(xs: list[float]) -> dict:
    return {
        "runs_s": [round(x, 3) for x in xs],
        "median_s": round(statistics.median(xs), 3),
        "min_s": round(min(xs), 3),
        "max_s": round(max(xs), 3),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    load_at_start = os.getloadavg()

    scratch = Path(tempfile.mkdtemp(prefix="rbo-"))  # Ray's session files too: short paths
    os.environ["RAY_TMPDIR"] = str(scratch / "ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ["ASSISTRON_RAY_CACHE"] = str(scratch / "models")
    import ray

    from assistron.assembly.system import Models
    from assistron.experiments.sweep import run_sweep
    from assistron.util.machine import cpu_name

    specs, models, n = _specs(args.episodes), Models(), args.episodes
    runs: dict[str, list[float]] = {"local": [], "ray": [], "ray_warm": []}
    startup: list[float] = []
    shutdown: list[float] = []
    loads: list[dict] = []
    results: dict[str, dict] = {}

    def sweep(name: str, r: int, **kw) -> None:
        out = scratch / f"{name}{r}"
        wall, load = _timed(
            lambda: run_sweep(specs, models, out, args.workers, progress=False, **kw)
        )
        runs[name].append(wall)
        loads.append({"round": r, "run": name, "wall_s": round(wall, 3), **load})
        results[f"{name}{r}"] = _episodes(out)
        print(f"round {r} {name:9s} {wall:6.2f} s  load {load['load1_before']}", flush=True)

    def ray_runs(r: int) -> None:
        sweep("ray", r, backend="ray")  # init + sweep + shutdown inside run_sweep
        t = time.perf_counter()
        ray.init(
            address="local",
            num_cpus=args.workers,
            include_dashboard=False,
            logging_level="WARNING",
            log_to_driver=False,
        )
        startup.append(time.perf_counter() - t)
        try:
            # warm the workers (import assistron, build one system), then time a whole sweep
            run_sweep(
                specs[: args.workers],
                models,
                scratch / f"warmup{r}",
                args.workers,
                progress=False,
                backend="ray",
            )
            sweep("ray_warm", r, backend="ray")
        finally:
            t = time.perf_counter()
            ray.shutdown()
            shutdown.append(time.perf_counter() - t)

    try:
        for r in range(args.rounds):
            if r % 2 == 0:
                sweep("local", r, backend="local")
                ray_runs(r)
            else:
                ray_runs(r)
                sweep("local", r, backend="local")
        reference = results["local0"]
        mismatches = [
            {
                "run": run,
                "episode": key,
                "fields": sorted(f for f in ref if got.get(key, {}).get(f) != ref[f]),
            }
            for run, got in results.items()
            for key, ref in reference.items()
            if got.get(key) != ref
        ]
        identical = not mismatches
    finally:
        shutil.rmtree(scratch, ignore_errors=True)

    local, cold, warm = (statistics.median(runs[k]) for k in ("local", "ray", "ray_warm"))
    report = {
        "hardware": {"cpu": cpu_name(), "logical_cpus": os.cpu_count()},
        "load_average_at_start": [round(x, 2) for x in load_at_start],
        "protocol": (
            f"{n} Direct episodes (population(n, seed=0), open_drawer, 25 s cut), "
            f"{args.workers} workers, {args.rounds} rounds alternating local / Ray first; "
            "local = spawn process pool (workers start and import each sweep); ray = "
            "run_sweep(backend='ray') from nothing (ray.init num_cpus=workers + sweep + "
            "shutdown, as the CLI); ray_warm = a sweep in a running session whose workers ran "
            "an episode each before. Run under nice on a machine shared with other jobs."
        ),
        "ray_version": ray.__version__,
        "episodes": n,
        "workers": args.workers,
        "results_identical_across_backends_and_rounds": identical,
        "mismatches": mismatches,
        "wall": {k: _stats(v) for k, v in runs.items()},
        "ray_init_s": _stats(startup),
        "ray_shutdown_s": _stats(shutdown),
        "overhead_per_episode_s": {
            "ray_vs_local": round((cold - local) / n, 3),
            "ray_warm_vs_local": round((warm - local) / n, 3),
            "ray_vs_local_per_round": [
                round((a - b) / n, 3) for a, b in zip(runs["ray"], runs["local"], strict=True)
            ],
            "ray_excluding_init_and_shutdown_vs_local": round(
                (cold - statistics.median(startup) - statistics.median(shutdown) - local) / n, 3
            ),
        },
        "ratio": {
            "ray_over_local": round(cold / local, 3),
            "ray_warm_over_local": round(warm / local, 3),
        },
        "per_run_load": loads,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("wall", "overhead_per_episode_s", "ratio")}))
    print(f"wrote {args.out}")
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
