"""Asynchronous execution (real-time chunking) against synchronous, under inference delay.

Two parts, each synchronous vs asynchronous (``LoopConfig.execution``) at every delay:

**Wall time** (``loop``): the system `assistron run` builds (Assistron, the shipped embedded
policy and detector, 1 torch thread, the detector only when it can change the mode, recording
off so that the loop's own costs are what is timed) with a scripted gamepad, paced to 15 Hz by
:class:`assistron.assembly.realtime.RealtimeRunner` for ``--seconds`` of control. The delay is
added to
every plan in wall time (:class:`assistron.policies.delayed.DelayedPolicy`: 0, 50, 100, 200 ms
on top of the policy's own compute), plus the policy behind `assistron serve` on loopback (a
subprocess, 1 thread). Per run: missed deadlines (all, and those on a tick that planned, or, in
async, that submitted or received a chunk), robot-side periods coasted, tick p50/p99, the
inter-chunk jump (:func:`assistron.experiments.smoothness.boundary_jumps` on the executed
command: what the arm sees at each new chunk), chunks accepted / discarded, the measured delay.

**Simulated time** (``experiments``): scene recovery (5 sub-tasks, 420 s) with the first
``--users`` users of the README's 17-user population (seed 100, scene seed 100 + i), the
delay simulated in simulated time (``EpisodeSpec.simulated_delay``, seeded: the result does not
depend on this machine's load):
partial success, completion time, stalled periods, jumps, chunks discarded.

Targets (issue 21): 0 deadline misses caused by planning at every delay up to 200 ms; the
inter-chunk jump at 100 ms within 1.2x of the zero-delay run. Writes
``benchmarks/results/async.json``.

    .venv/bin/python benchmarks/async.py [--seconds 30] [--users 3] [--skip-experiments]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
DELAYS = (0.0, 0.05, 0.1, 0.2)
EXECUTIONS = ("sync", "async")


def _median(xs: Any) -> float | None:
    xs = list(xs)
    return float(np.median(xs)) if xs else None


def wall_run(seconds: float, execution: str, delay: float, policy: str | None) -> dict:
    """One paced run of `assistron run`'s system; see the module docstring."""
    import torch

    from assistron.app.run import system_config_of
    from assistron.assembly.realtime import RealtimeRunner
    from assistron.assembly.system import build_system
    from assistron.experiments.smoothness import boundary_jumps
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.person import PersonInput
    from realtime import scripted_frames

    torch.set_num_threads(1)
    argv = ["--seconds", str(seconds), "--no-record", "--execution", execution]
    argv += ["--policy", policy] if policy else []
    argv += ["--policy-delay", str(delay)] if delay else []
    frames = scripted_frames(seconds)
    system = build_system(system_config_of(argv), lambda env: PersonInput(ScriptedTeleop(frames)))
    loop, planning_misses, recs = system.loop, 0, []
    try:
        loop.reset(seed=0)
        runner = RealtimeRunner(loop)
        runner.tick()  # warm: the first tick creates the cameras' GL context (not counted)
        runner.stats = type(runner.stats)(runner.period)
        while loop.ticks < len(frames) and not loop.done:
            before = _async_counts(loop)
            missed = runner.stats.missed
            out = runner.tick()
            recs += out
            planned = out[0].replanned if execution == "sync" else _async_counts(loop) != before
            planning_misses += planned and runner.stats.missed > missed
        stats = loop.async_stats
    finally:
        system.close()
    rt = runner.stats.summary()
    jumps = boundary_jumps(
        [r.executed[:7] for r in recs], [r.replanned for r in recs], [r.mode.value for r in recs]
    )
    row = {
        "execution": execution,
        "delay_s": delay,
        "policy": policy or "embedded",
        "ticks": rt["ticks"],
        "missed_deadlines": rt["missed_deadlines"],
        "miss_rate": rt["miss_rate"],
        "missed_on_planning_ticks": int(planning_misses),
        "coasted_periods": rt["coasted_periods"],
        "tick_ms_p50": rt["tick_ms_p50"],
        "tick_ms_p99": rt["tick_ms_p99"],
        "chunks": int(sum(r.replanned for r in recs)),
        "jump_median": _median(jumps),
        "jump_n": len(jumps),
        "modes": {m: sum(r.mode.value == m for r in recs) for m in ("auto", "assist", "voice")},
    }
    if stats is not None:
        row.update(
            {
                "accepted": stats.accepted,
                "discarded_stale": stats.discarded_stale,
                "discarded_late": stats.discarded_late,
                "starved_ticks": stats.starved_ticks,
                "delay_steps_median": _median(stats.delays),
                "latency_ms_median": 1e3 * (_median(stats.latencies_s) or 0.0),
            }
        )
    return row


def _async_counts(loop: Any) -> tuple[int, int]:
    s = loop.async_stats
    return (0, 0) if s is None else (s.requests, s.accepted + s.discarded_stale + s.discarded_late)


def wall_part(seconds: float, remote: bool) -> list[dict]:
    rows = []
    for delay in DELAYS:
        for execution in EXECUTIONS:
            rows.append(wall_run(seconds, execution, delay, None))
            _print(rows[-1])
    if remote:
        from serve import start_server

        proc, url = start_server("embedded", threads=1)
        try:
            for execution in EXECUTIONS:
                rows.append(wall_run(seconds, execution, 0.0, url))
                _print(rows[-1])
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return rows


def _print(r: dict) -> None:
    jump = "-" if r["jump_median"] is None else f"{r['jump_median']:.3f}"
    remote = r["policy"].startswith("ws://")
    where = "loopback server" if remote else f"+{1e3 * r['delay_s']:.0f} ms"
    print(
        f"{r['execution']:5s} {where:>16s}: {r['missed_deadlines']:3d} missed "
        f"({r['missed_on_planning_ticks']} on planning ticks), {r['coasted_periods']} coasted, "
        f"p99 {r['tick_ms_p99']:.0f} ms, jump {jump} rad/s, "
        f"{r.get('discarded_stale', 0) + r.get('discarded_late', 0)} discarded",
        flush=True,
    )


def experiments_part(users: int, workers: int, time_limit: float) -> list[dict]:
    from assistron.assembly.system import Models
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep
    from assistron.users.profiles import population

    people = population(17, seed=100)[:users]  # the README's protocol: seed 100, scene 100 + i
    rows = []
    with tempfile.TemporaryDirectory(prefix="assistron-async-") as tmp:
        for delay in DELAYS:
            for execution in EXECUTIONS:
                specs = specs_for(
                    ["assistron"],
                    people,
                    100,
                    (),
                    time_limit_s=time_limit,
                    simulated_delay=str(delay),
                    execution=execution,
                )
                t0 = time.perf_counter()
                out = Path(tmp) / f"{execution}_{delay}"
                results = run_sweep(specs, Models(), out, workers=workers, progress=False)
                rows.append(_experiment_row(results, execution, delay, time.perf_counter() - t0))
                r = rows[-1]
                print(
                    f"scene recovery {execution:5s} +{1e3 * delay:.0f} ms: partial success "
                    f"{r['partial_success_mean']:.3f}, completion {r['completion_time_mean']:.0f}"
                    f" s, stalled {r['stalled_periods']}, jump {r['jump_median']}",
                    flush=True,
                )
    return rows


def _experiment_row(results: list[dict], execution: str, delay: float, wall_s: float) -> dict:
    ex = [r["execution"] for r in results]
    jumps = [j for e in ex for j in e["jumps"]]
    return {
        "execution": execution,
        "simulated_delay_s": delay,
        "users": [r["user"] for r in results],
        "partial_success": [r["partial_success"] for r in results],
        "partial_success_mean": float(np.mean([r["partial_success"] for r in results])),
        "completion_time_mean": float(np.mean([r["completion_time"] for r in results])),
        "joystick_share_mean": float(np.mean([r["joystick_share"] for r in results])),
        "stalled_periods": int(sum(e["stalled_periods"] for e in ex)),
        "starved_ticks": int(sum(e["starved_ticks"] for e in ex)),
        "discarded": int(sum(e["discarded"] for e in ex)),
        "chunks": int(sum(e["chunks"] for e in ex)),
        "jump_median": _median(jumps),
        "wall_s": wall_s,
    }


def targets(loop: list[dict], exps: list[dict]) -> dict:
    def jump(rows: list[dict], execution: str, key: str, delay: float) -> float | None:
        return next(
            (r["jump_median"] for r in rows if r["execution"] == execution and r[key] == delay),
            None,
        )

    def ratio(rows: list[dict], key: str) -> float | None:
        a, b = jump(rows, "async", key, 0.1), jump(rows, "async", key, 0.0)
        return None if a is None or not b else a / b

    up_to_200 = [r for r in loop if r["execution"] == "async" and r["delay_s"] <= 0.2]
    out = {
        "async_missed_on_planning_ticks_up_to_200ms": sum(
            r["missed_on_planning_ticks"] for r in up_to_200
        ),
        "async_missed_deadlines_up_to_200ms": sum(r["missed_deadlines"] for r in up_to_200),
        "jump_ratio_100ms_over_0ms_wall": ratio(loop, "delay_s"),
        "jump_ratio_100ms_over_0ms_simulated": ratio(exps, "simulated_delay_s"),
    }
    out["zero_planning_misses_met"] = out["async_missed_on_planning_ticks_up_to_200ms"] == 0
    ratios = [v for k, v in out.items() if k.startswith("jump_ratio") and v is not None]
    out["jump_within_1.2x_met"] = bool(ratios) and all(v <= 1.2 for v in ratios)
    return out


def main(argv: list[str] | None = None) -> int:
    from assistron.util.machine import cpu_name

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0, help="paced seconds per wall-time run")
    p.add_argument("--users", type=int, default=3)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--time-limit", type=float, default=420.0)
    p.add_argument("--no-remote", action="store_true")
    p.add_argument("--skip-experiments", action="store_true")
    p.add_argument("--skip-loop", action="store_true")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/async.json")
    args = p.parse_args(argv)
    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    result: dict[str, Any] = {
        "hardware": {
            "cpu": cpu_name(),
            "logical_cpus": os.cpu_count(),
            "load_average_at_start": list(os.getloadavg()),
        },
        "loop": old.get("loop", []),
        "experiments": old.get("experiments", []),
    }
    if not args.skip_loop:
        result["loop"] = wall_part(args.seconds, remote=not args.no_remote)
        result["hardware"]["load_average_after_loop"] = list(os.getloadavg())
    if not args.skip_experiments:
        result["experiments"] = experiments_part(args.users, args.workers, args.time_limit)
    result["hardware"]["load_average_at_end"] = list(os.getloadavg())
    result["targets"] = targets(result["loop"], result["experiments"])
    result["settings"] = {
        "seconds": args.seconds,
        "users": args.users,
        "time_limit_s": args.time_limit,
        "delays_s": list(DELAYS),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(json.dumps(result["targets"], indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
