"""Soak test: many experiment episodes in ONE process, alternating methods (the sweep segfault).

Long sweeps died with a segmentation fault in an Assistron episode that followed other episodes
in the same worker: once a MuJoCo EGL context exists, importing ``triton`` (which torchvision,
``torch._dynamo`` and ``torch.compile`` import lazily) crashes the process; the fix,
:func:`assistron.util.gl.before_gl_context`, imports triton before the first renderer.

This script runs ``--episodes`` episodes (default 200) of the experiment harness
(:func:`assistron.experiments.harness.run_episode` with the shipped models) in one worker
process, cycling ``direct``, ``vla``, ``assistron`` over the 17 users of ``population(17,
seed=100)``, one sub-task (``open_drawer``) and ``--time-limit`` seconds of simulated time. The
worker has :mod:`faulthandler` enabled and appends one JSON line per episode (wall time, RSS,
peak RSS, outcome) as soon as it ends, so a crash leaves the episodes before it on record.

The orchestrator (the default mode) starts the workers as subprocesses and writes
``benchmarks/results/soak_episodes.json``:

* ``with_fix``: ``--episodes`` episodes as shipped;
* ``without_fix`` (``--without-fix-episodes``, default 30; 0 skips it): the same loop with
  ``before_gl_context`` monkeypatched to a no-op (nothing in ``src`` changes), expected to die
  with SIGSEGV at the first Assistron episode after a rendered (VLA) one;
* ``malloc_check`` (``--malloc-check-episodes``, default 12; 0 skips it): a shorter soak under
  heap checkers: glibc's (``LD_PRELOAD=libc_malloc_debug.so.0``, ``MALLOC_CHECK_=3``,
  ``GLIBC_TUNABLES=glibc.malloc.check=3``; freed memory perturbed, tcache off so frees go
  through the checked bins) and CPython's debug allocator (``PYTHONMALLOC=debug``: guard bytes
  around every Python allocation, freed memory poisoned); each aborts on the corruption it
  detects. The worker records whether glibc's check mode is really on (``malloc_usable_size``
  of a 100-byte block is exactly 100 only in check mode): on glibc 2.36 with this CPython it
  was not, although the same variables do catch a one-byte overflow in a C program.

Run on a shared machine with ``nice -n 10`` (torch uses ``--threads`` threads, default 1)::

    nice -n 10 .venv/bin/python benchmarks/soak_episodes.py --episodes 200
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "soak_episodes.json"
METHODS = ("direct", "vla", "assistron")
MALLOC_DEBUG = "libc_malloc_debug.so.0"


def rss_mb() -> float:
    """Current resident set size (VmRSS of /proc/self/status) in MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def heap_probe() -> dict[str, Any]:
    """Is glibc's malloc check mode active in this process, is freed memory perturbed?"""
    import ctypes

    libc = ctypes.CDLL(None)
    libc.malloc.restype = ctypes.c_void_p
    libc.malloc_usable_size.argtypes = [ctypes.c_void_p]
    libc.malloc_usable_size.restype = ctypes.c_size_t
    libc.free.argtypes = [ctypes.c_void_p]
    block = libc.malloc(100)
    usable = int(libc.malloc_usable_size(block))
    ctypes.memset(block, 0, 100)
    libc.free(block)
    after_free = ctypes.string_at(block + 48, 1)[0]  # read-after-free, on purpose: a probe
    return {
        "malloc_check_active": usable == 100,
        "usable_size_of_100": usable,
        "freed_byte": after_free,
        "perturbed": after_free != 0,
        "pythonmalloc": os.environ.get("PYTHONMALLOC"),
    }


def worker(args: argparse.Namespace) -> int:
    """Run the episodes in this process, one JSON line per finished episode to ``--progress``."""
    faulthandler.enable()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(args.threads)
    if args.without_fix:
        import assistron.sim.env as env_module
        import assistron.util.gl as gl

        def no_op() -> None:
            return None

        gl.before_gl_context = no_op  # the env calls the name it imported:
        env_module.before_gl_context = no_op
    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, run_episode
    from assistron.users.profiles import population

    users = population(17, seed=100)
    models = Models()
    out = Path(args.progress)
    with out.open("a") as fh:
        fh.write(
            json.dumps(
                {
                    "event": "start",
                    "pid": os.getpid(),
                    "rss_mb": rss_mb(),
                    "triton_loaded": "triton" in sys.modules,
                    "heap": heap_probe(),
                }
            )
            + "\n"
        )
        fh.flush()
        for i in range(args.episodes):
            method = METHODS[i % len(METHODS)]
            spec = EpisodeSpec(
                method,
                users[i % len(users)],
                1000 + i,
                ("open_drawer",),
                time_limit_s=args.time_limit,
            )
            t0 = time.perf_counter()
            res = run_episode(spec, models)
            row = {
                "event": "episode",
                "i": i,
                "method": method,
                "user": spec.user.name,
                "seed": spec.seed,
                "wall_s": round(time.perf_counter() - t0, 3),
                "rss_mb": round(rss_mb(), 1),
                "max_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                "completed": res.completed,
                "completion_time_s": round(res.completion_time, 3),
                "termination_reason": res.termination_reason,
                "triton_loaded": "triton" in sys.modules,
            }
            fh.write(json.dumps(row) + "\n")
            fh.flush()
    return 0


def run_worker(
    name: str, episodes: int, args: argparse.Namespace, extra_env: dict[str, str], flags: list[str]
) -> dict[str, Any]:
    """One worker subprocess; its episodes, exit status and the tail of its stderr."""
    progress = Path(args.work_dir) / f"{name}.jsonl"
    progress.parent.mkdir(parents=True, exist_ok=True)
    progress.unlink(missing_ok=True)
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        "--episodes",
        str(episodes),
        "--time-limit",
        str(args.time_limit),
        "--threads",
        str(args.threads),
        "--progress",
        str(progress),
        *flags,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads), **extra_env}
    print(f"[{name}] {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        check=False,
    )
    wall = time.perf_counter() - t0
    rows = [json.loads(ln) for ln in progress.read_text().splitlines() if ln.strip()]
    eps = [r for r in rows if r.get("event") == "episode"]
    start = next((r for r in rows if r.get("event") == "start"), {})
    rc = proc.returncode
    sig = signal.Signals(-rc).name if rc < 0 else None
    crash_at = None
    if rc != 0 and len(eps) < episodes:
        i = len(eps)
        crash_at = {"i": i, "method": METHODS[i % len(METHODS)]}
    fault = [ln for ln in proc.stderr.splitlines() if "Fatal Python error" in ln or "File " in ln]
    return {
        "env": extra_env,
        "flags": flags,
        "episodes_requested": episodes,
        "episodes_finished": len(eps),
        "crash_free": rc == 0 and len(eps) == episodes,
        "returncode": rc,
        "signal": sig,
        "crashed_in_episode": crash_at,
        "wall_s": round(wall, 1),
        "heap_probe": start.get("heap"),
        "stderr_tail": proc.stderr.splitlines()[-40:],
        "faulthandler": fault[:25],
        "summary": summarize(eps),
        "episodes": eps,
    }


def summarize(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Wall time per method, RSS at the start/end and its growth per episode after warm-up."""
    if not eps:
        return {}
    out: dict[str, Any] = {"wall_s_median": {}, "completed": {}}
    for m in METHODS:
        w = [e["wall_s"] for e in eps if e["method"] == m]
        if w:
            out["wall_s_median"][m] = round(statistics.median(w), 2)
            out["completed"][m] = f"{sum(e['completed'] for e in eps if e['method'] == m)}/{len(w)}"
    rss = [e["rss_mb"] for e in eps]
    out["rss_mb_first"], out["rss_mb_last"], out["rss_mb_max"] = rss[0], rss[-1], max(rss)
    out["max_rss_mb"] = eps[-1]["max_rss_mb"]
    warm = rss[len(METHODS) * 2 :]  # after every method has run twice (caches, allocator pools)
    if len(warm) >= 6:
        xs = range(len(warm))
        mx, my = statistics.fmean(xs), statistics.fmean(warm)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, warm, strict=True)) / sum(
            (x - mx) ** 2 for x in xs
        )
        out["rss_mb_per_episode_after_warmup"] = round(slope, 3)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--time-limit", type=float, default=15.0, help="simulated seconds / episode")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--without-fix-episodes", type=int, default=30)
    p.add_argument("--malloc-check-episodes", type=int, default=12)
    p.add_argument("--out", default=str(RESULTS))
    p.add_argument("--work-dir", default="/tmp/assistron_soak", help="progress files")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--without-fix", action="store_true", help="worker: no-op before_gl_context")
    p.add_argument("--progress", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)

    runs: dict[str, Any] = {}
    out = Path(args.out)

    def save() -> None:
        import platform

        import mujoco
        import torch

        try:
            import triton

            triton_version = triton.__version__
        except ImportError:
            triton_version = None
        payload = {
            "what": "episodes of the experiment harness in one process, methods alternating",
            "command": " ".join([Path(sys.executable).name, *sys.argv]),
            "setup": {
                "time_limit_s": args.time_limit,
                "subtasks": ["open_drawer"],
                "users": "population(17, seed=100)[i % 17]",
                "seeds": "1000 + i",
                "methods_cycle": list(METHODS),
                "torch_threads": args.threads,
                "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            },
            "versions": {
                "python": platform.python_version(),
                "torch": torch.__version__,
                "triton": triton_version,
                "mujoco": mujoco.__version__,
            },
            "runs": runs,
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(payload, indent=1) + "\n")
        os.replace(tmp, out)

    if args.without_fix_episodes > 0:
        runs["without_fix"] = run_worker(
            "without_fix", args.without_fix_episodes, args, {}, ["--without-fix"]
        )
        save()
    if args.malloc_check_episodes > 0:
        env = {
            "LD_PRELOAD": MALLOC_DEBUG,
            "MALLOC_CHECK_": "3",
            "GLIBC_TUNABLES": "glibc.malloc.check=3:glibc.malloc.perturb=165:"
            "glibc.malloc.tcache_count=0",
            "MALLOC_PERTURB_": "165",
            "PYTHONMALLOC": "debug",
        }
        runs["malloc_check"] = run_worker("malloc_check", args.malloc_check_episodes, args, env, [])
        save()
    if args.episodes > 0:
        runs["with_fix"] = run_worker("with_fix", args.episodes, args, {}, [])
        save()
    for name, r in runs.items():
        print(
            f"{name}: {r['episodes_finished']}/{r['episodes_requested']} episodes, rc "
            f"{r['returncode']} {r['signal'] or ''} crash at {r['crashed_in_episode']}"
        )
    return 0 if runs.get("with_fix", {}).get("crash_free", True) else 1


if __name__ == "__main__":
    sys.exit(main())
