"""Render what is read: how much the consumer-size cameras change the policy's chunks and the
detector's decisions on the frozen start states, and what a render costs at each size.

    .venv/bin/python benchmarks/render_fidelity.py [--scales 1,1.5,2] [--states 120]

For each render scale (each camera at ``scale`` times the largest size a model reads it at,
capped at 224: :func:`assistron.assembly.system.render_sizes`) every start state is restored and the
shipped policy's chunk (same noise) and the shipped detector's ``p_it`` compared between
224-pixel frames (what each consumer downsampled before) and the consumer sizes
(:mod:`assistron.experiments.render_check`). Then the CPU time of one render per size (the
fastest of 8 rounds of 10 renders, wrist and exterior camera; all threads of the process).
Writes ``benchmarks/results/render_fidelity.json``.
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


def render_costs(sizes=(64, 96, 128, 144, 192, 224), rounds: int = 8) -> dict[str, dict]:
    """CPU ms per render (update_scene + render + copy) per size and camera, fastest round."""
    import mujoco

    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    env = SceneRecoveryEnv(EnvConfig())
    env.reset(seed=3)
    renderers = {n: mujoco.Renderer(env.model, n, n) for n in sizes}
    best: dict[str, dict] = {}
    try:
        for _ in range(rounds):
            for n, r in renderers.items():
                for cam in ("wrist", "exterior"):
                    r.update_scene(env.data, camera=cam)
                    r.render()
                    c0 = time.process_time()
                    for _ in range(10):
                        r.update_scene(env.data, camera=cam)
                        r.render().copy()
                    ms = 1e3 * (time.process_time() - c0) / 10
                    row = best.setdefault(str(n), {})
                    row[cam] = min(row.get(cam, ms), ms)
    finally:
        for r in renderers.values():
            r.close()
        env.close()
    return best


def main(argv: list[str] | None = None) -> int:
    import torch

    from assistron.assembly.system import load_detector, load_policy
    from assistron.experiments.render_check import check_states, summarize
    from assistron.experiments.start_states import load_dataset
    from assistron.util.machine import cpu_name

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scales", default="1,1.5,2")
    parser.add_argument("--states", type=int, default=120, help="the first N frozen states")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks/results/render_fidelity.json"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    policy, detector = load_policy(None), load_detector(None)
    states = load_dataset()[: args.states]
    from tqdm import tqdm

    scales = {}
    for scale in tqdm([float(s) for s in args.scales.split(",")], desc="render scales"):
        sizes, checks = check_states(states, policy, detector, scale=scale)
        summary = summarize(checks)
        if scale != 2.0:
            summary.pop("per_state")
        scales[f"{scale:g}"] = {"sizes": sizes, **summary}
        c, p = summary["chunk_diff_rad_s"], summary["p_it_diff"]
        tqdm.write(
            f"scale {scale:g} {sizes}: chunk diff median {c['median']:.4f} p90 {c['p90']:.4f} "
            f"max {c['max']:.4f} rad/s; |dp_it| max {p['max']:.3f}; decisions agree "
            f"{summary['decisions_agree']}/{summary['states']}"
        )
    costs = render_costs()
    print(
        "render CPU ms (wrist / exterior):",
        {n: (round(v["wrist"], 2), round(v["exterior"], 2)) for n, v in costs.items()},
    )
    result = {
        "machine": {
            "cpu": cpu_name(),
            "torch_threads": 1,
            "load_average_before": load_before,
            "load_average_after": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        },
        "what": "policy chunk (same noise) and detector p_it from consumer-size renders vs 224 px "
        "frames downsampled by each consumer, on the frozen start states (start_states_v1)",
        "default_scale": 2.0,
        "scales": scales,
        "render_cpu_ms": costs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
