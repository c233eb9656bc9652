"""Real time under load: `assistron run`'s own loop and a sweep's throughput, alone and beside
CPU-bound background processes.

For each load (0, 1, 2 busy-looping processes) and each execution (asynchronous: real-time
chunking, `assistron run`'s default; synchronous, side by side): the system `assistron run`
builds (Assistron, shipped policy and detector, recording on, 1 torch thread, detector only
when it can change the mode) with a scripted gamepad, paced by
:class:`assistron.assembly.realtime.RealtimeRunner` for ``--seconds`` of simulated time: achieved
tick rate, deadline-miss rate at 15 Hz, p50/p99 tick time. Then a short sweep (``--episodes``
Assistron episodes, 1 worker) alone and beside one load: episode throughput and the slowdown
ratio. Writes ``benchmarks/results/realtime.json``.

    .venv/bin/python benchmarks/realtime.py [--seconds 60] [--loads 0 1 2]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def _busy() -> None:  # pragma: no cover - a background load
    while True:
        pass


class Load:
    """``n`` CPU-bound processes for the duration of a ``with`` block."""

    def __init__(self, n: int) -> None:
        self.n, self.procs = n, []

    def __enter__(self):
        ctx = mp.get_context("spawn")
        self.procs = [ctx.Process(target=_busy, daemon=True) for _ in range(self.n)]
        for p in self.procs:
            p.start()
        time.sleep(0.5 if self.n else 0.0)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.terminate()
            p.join()


def scripted_frames(seconds: float) -> list:
    """A person who lets the robot work, nudges the stick now and then and grasps once."""
    from assistron.teleop.mapping import axes_from_controls

    idle, push = axes_from_controls(), axes_from_controls(left=(0.3, 0.6))
    grasp = axes_from_controls(pressed=("a",))
    block = [idle] * 75 + [push] * 30 + [idle] * 30 + [grasp] * 11 + [idle] * 30
    n = round(seconds * 15)
    return (block * (n // len(block) + 1))[:n]


def run_loop(seconds: float, out: Path, execution: str = "async") -> dict:
    import torch

    from assistron.app import run
    from assistron.assembly.realtime import RealtimeRunner
    from assistron.assembly.system import build_system
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.person import PersonInput

    torch.set_num_threads(1)
    config = run.system_config_of(["--seconds", str(seconds), "--execution", execution])
    frames = scripted_frames(seconds)
    system = build_system(config, lambda env: PersonInput(ScriptedTeleop(frames)))
    writer = run._episode_writer(out / "dataset")
    try:
        loop = system.loop
        loop.reset(seed=0)
        runner = RealtimeRunner(loop)
        modes: dict[str, int] = {}
        while loop.ticks < len(frames) and not loop.done:
            obs = loop.obs
            images = run._frame_images(obs)
            for rec in runner.tick():
                writer.add_frame(run._frame(obs, images, rec))
                modes[rec.mode.value] = modes.get(rec.mode.value, 0) + 1
        writer.save_episode(task=config.prompt)
    finally:
        writer.close()
        system.close()
    return {**runner.stats.summary(), "modes": modes}


def run_sweep_once(episodes: int, out: Path) -> dict:
    from assistron.assembly.system import Models
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep
    from assistron.users.profiles import population

    specs = specs_for(
        ["assistron"], population(episodes, seed=100), 100, ("open_drawer",), time_limit_s=60.0
    )
    t0 = time.perf_counter()
    run_sweep(specs, Models(), out, workers=1, progress=False)
    wall = time.perf_counter() - t0
    return {"episodes": episodes, "wall_s": wall, "episodes_per_min": 60 * episodes / wall}


def main(argv: list[str] | None = None) -> int:
    from assistron.util.machine import cpu_name

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--loads", type=int, nargs="*", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument(
        "--executions",
        nargs="*",
        default=["async", "sync"],
        help="loop execution modes to measure, side by side at each load",
    )
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/realtime.json")
    args = p.parse_args(argv)
    result = {
        "hardware": {
            "cpu": cpu_name(),
            "logical_cpus": os.cpu_count(),
            "load_average_1min_at_start": os.getloadavg()[0],
        },
        "loop": {},
        "sweep": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.loads:
            with Load(n):
                for ex in args.executions:
                    r = run_loop(args.seconds, Path(tmp) / f"loop{n}{ex}", ex)
                    result["loop"].setdefault(ex, {})[f"{n} background processes"] = r
                    print(
                        f"loop ({ex}), {n} busy processes beside: {r['rate_hz']:.1f} Hz, "
                        f"{100 * r['miss_rate']:.2f}% missed, p99 {r['tick_ms_p99']:.1f} ms"
                    )
        for n in (0, 1):
            with Load(n):
                r = run_sweep_once(args.episodes, Path(tmp) / f"sweep{n}")
            result["sweep"][f"{n} background processes"] = r
            print(f"sweep, {n} busy processes beside: {r['episodes_per_min']:.2f} episodes/min")
    s = result["sweep"]
    if "0 background processes" in s and "1 background processes" in s:
        result["sweep_slowdown_beside_one_load"] = (
            s["0 background processes"]["episodes_per_min"]
            / s["1 background processes"]["episodes_per_min"]
        )
    result["targets"] = {
        "loop": ">= 15 Hz with < 1% missed deadlines beside one background process on 2 cores",
        "sweep": "slowdown <= ~2x beside one",
    }
    result["hardware"]["load_average_1min_at_end"] = os.getloadavg()[0]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
