"""Simulation benchmark: control-step throughput and scripted-expert success per sub-task.

    .venv/bin/python benchmarks/sim.py [--seeds 50] [--full-seeds 20] [--quick]
                                       [--out benchmarks/results/sim.json]

Part 1 times ``env.step`` (15 Hz control, 16 physics substeps each) with cameras off, the wrist
camera only, and both cameras at 224x224 (MuJoCo offscreen EGL on the CPU; shadows and MSAA off).
Part 2 runs the privileged scripted expert (``assistron.sim.expert``) on every sub-task from
``--seeds`` seeded initial scenes (a grape episode first opens the drawer if needed), and on the
whole five-sub-task sequence from ``--full-seeds`` scenes, and (part 3) on the whole sequence
under the domain-randomization preset from ``--dr-seeds`` scenes. Targets: >= 150 steps/s without
cameras, >= 30 steps/s with both, >= 95% expert success per sub-task.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.sim.expert import rollout
from assistron.sim.subtasks import PAPER_SUBTASKS as SUBTASKS
from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]


def steps_per_second(exterior: bool, wrist: bool, steps: int, size: int = 224) -> float:
    """Control steps per second with a small random joint-velocity action."""
    env = SceneRecoveryEnv(EnvConfig(image_size=size, render_exterior=exterior, render_wrist=wrist))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = np.concatenate(
        [rng.uniform(-0.2, 0.2, (steps, 7)), rng.uniform(0, 1, (steps, 1))], axis=1
    )
    for a in actions[:5]:  # warm-up (renderer context, caches)
        env.step(a)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def expert_success(seeds: int, full_seeds: int) -> dict:
    """Expert success counts per sub-task and for the whole sequence."""
    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    out: dict = {"per_subtask": {}, "full_sequence": {}}
    for name in SUBTASKS:
        ok, steps, failures = 0, [], []
        for s in range(seeds):
            r = rollout(env, (name,), seed=s)
            ok += r.success[name]
            steps.append(r.steps)
            if not r.success[name]:
                failures.append(s)
        out["per_subtask"][name] = {
            "success": ok,
            "episodes": seeds,
            "rate": ok / seeds,
            "mean_steps": float(np.mean(steps)),
            "failed_seeds": failures,
        }
        print(f"  {name:<24} {ok:>3}/{seeds}  mean {np.mean(steps):.0f} steps", flush=True)
    if full_seeds > 0:
        partial, complete, steps = [], 0, []
        for s in range(full_seeds):
            r = rollout(env, SUBTASKS, seed=1000 + s)
            partial.append(0.2 * sum(r.success.values()))
            complete += all(r.success.values())
            steps.append(r.steps)
        out["full_sequence"] = {
            "episodes": full_seeds,
            "all_five": complete,
            "mean_partial_success": float(np.mean(partial)),
            "mean_sim_seconds": float(np.mean(steps) / 15.0),
        }
        print(
            f"  {'all five (sequence)':<24} {complete:>3}/{full_seeds}  mean partial "
            f"{np.mean(partial):.2f}, {np.mean(steps) / 15:.0f} s sim time",
            flush=True,
        )
    env.close()
    return out


def expert_domain_randomized(seeds: int) -> dict:
    """Whole-sequence expert success under the wide domain-randomization preset.

    Only sub-tasks whose object is present count (DR removes objects at random).
    """
    from assistron.sim.randomization import RandomizationConfig

    env = SceneRecoveryEnv(
        EnvConfig(
            render_exterior=False,
            render_wrist=False,
            randomization=RandomizationConfig.domain_randomized(),
        )
    )
    obj = {
        "open_drawer": None,
        "grape_in_drawer": "grape",
        "avocado_in_box": "avocado",
        "marker_in_red_cup": "marker",
        "toothpaste_in_blue_cup": "toothpaste",
    }
    counts = {k: [0, 0] for k in SUBTASKS}
    for s in range(seeds):
        r = rollout(env, SUBTASKS, seed=2000 + s)
        for k, ok in r.success.items():
            if obj[k] is None or obj[k] in env.layout.present:
                counts[k][0] += ok
                counts[k][1] += 1
    env.close()
    out = {
        k: {"success": a, "present": n, "rate": a / n if n else None}
        for k, (a, n) in counts.items()
    }
    for k, v in out.items():
        print(f"  {k:<24} {v['success']:>3}/{v['present']}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--full-seeds", type=int, default=20)
    p.add_argument(
        "--dr-seeds",
        type=int,
        default=20,
        help="scenes for the domain-randomized whole-sequence run (0 to skip)",
    )
    p.add_argument("--quick", action="store_true", help="few steps and seeds (smoke test)")
    p.add_argument("--skip-expert", action="store_true")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/sim.json")
    args = p.parse_args(argv)
    n_blind, n_cam = (100, 20) if args.quick else (600, 150)
    seeds, full = (3, 1) if args.quick else (args.seeds, args.full_seeds)

    print(
        f"CPU: {cpu_name()} ({os.cpu_count()} logical cores), MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
    speed = {
        "cameras_off": steps_per_second(False, False, n_blind),
        "wrist_only": steps_per_second(False, True, n_cam),
        "both_cameras": steps_per_second(True, True, n_cam),
    }
    print(f"{'setting':<16} steps/s   (target)")
    targets = {"cameras_off": 150, "wrist_only": None, "both_cameras": 30}
    for k, v in speed.items():
        t = targets[k]
        print(f"{k:<16} {v:8.1f}   {'>= ' + str(t) if t else ''}")
    result: dict = {
        "hardware": {
            "cpu": cpu_name(),
            "logical_cores": os.cpu_count(),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
            "python": sys.version.split()[0],
            "mujoco_gl": os.environ["MUJOCO_GL"],
        },
        "settings": {
            "image_size": 224,
            "control_hz": 15,
            "substeps": 16,
            "steps_timed": {"cameras_off": n_blind, "with_cameras": n_cam},
        },
        "steps_per_second": speed,
    }
    if not args.skip_expert:
        print(f"expert success over {seeds} seeds per sub-task (no cameras):")
        t0 = time.perf_counter()
        result["expert"] = expert_success(seeds, full)
        result["expert"]["wall_seconds"] = time.perf_counter() - t0
        dr = 2 if args.quick else args.dr_seeds
        if dr > 0:
            print(f"expert under domain randomization, whole sequence, {dr} scenes:")
            result["expert_domain_randomized"] = expert_domain_randomized(dr)
    if not args.quick:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
