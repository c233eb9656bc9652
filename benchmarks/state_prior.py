"""Rung (c) of the prior ladder: record, train and evaluate the PRIVILEGED-state prior.

The prior (:mod:`assistron.policies.state`) sees the simulator's object poses and the robot's
proprioception, with the sub-task as language: an upper bound on the prior, not a VLA. This
script reproduces ``src/assistron/policies/checkpoints/state_prior.pt`` and
``benchmarks/results/state_prior.json``:

1. ``record``: image-free scripted-expert demonstrations on the seeds, scene distributions and
   DART noise of the shipped embedded policy (``benchmarks/results/policy_train.json``):
   2000-2069 mixed / DART 0.05, 2070-2139 mixed / DART 0.1, 1000-1039 the paper's table
   (drawer, grape, avocado). Resumable (one file per seed); held-out seeds are refused.
2. ``train``: flow matching on one torch thread (``--steps``, ``--max-minutes``), then export
   the inference checkpoint (no optimizer state).
3. ``eval``: :func:`assistron.policies.training.evaluate.evaluate_policy` with the
   ``EvalConfig`` of the shipped policy's ``benchmarks/results/policy.json`` (seeds 0-19, 20 s
   per sub-task, canonical prompts, the whole sequence from reset). The evaluator shows a policy
   only :data:`~assistron.policies.training.evaluate.POLICY_OBS_KEYS` (cameras and
   proprioception); for this privileged prior ``object_poses`` is added to that tuple for the
   run, nothing else differs.
4. ``report``: ``benchmarks/results/state_prior.json`` (config, data counts, training log,
   eval table beside the embedded policy's, chunk latency, hardware, wall times).

    nice -n 10 .venv/bin/python benchmarks/state_prior.py all [--workers 2] [--steps 5000]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

from assistron.util.files import atomic_write_text

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "outputs" / "state_prior"
RESULTS = ROOT / "benchmarks" / "results" / "state_prior.json"
EMBEDDED_RESULTS = ROOT / "benchmarks" / "results" / "policy.json"
CHECKPOINT = ROOT / "src" / "assistron" / "policies" / "checkpoints" / "state_prior.pt"
PAPER_FIRST_THREE = ("open_drawer", "grape_in_drawer", "avocado_in_box")

GROUPS: dict[str, dict[str, Any]] = {
    "demos_a": {"seeds": (2000, 2069), "randomization": "mixed", "dart_noise": 0.05},
    "demos_b": {"seeds": (2070, 2139), "randomization": "mixed", "dart_noise": 0.1},
    "demos_c": {
        "seeds": (1000, 1039),
        "randomization": "default",
        "dart_noise": 0.0,
        "subtasks": PAPER_FIRST_THREE,
    },
}
"""The shipped embedded policy's demonstration sets (policy_train.json ``demos_commands``)."""

SHIPPED_RUN_NOTES = (
    "provenance of the shipped run (2026-12-16): demonstrations recorded 03:14-03:21 UTC with "
    "the scripted expert before commit 080a574 (kinematics.nullspace in the expert's posture "
    "term); the evaluation (03:44-04:02) imported the working tree of 03:44, which already held "
    "080a574 and other sessions' uncommitted edits to sim/expert.py (the expert only sets up "
    "each sub-task's start there)",
)
"""Facts about the run that produced the shipped checkpoint and results (not recomputed)."""

_log = logging.getLogger("state_prior")


def _record_group(name: str, work: str) -> dict[str, Any]:
    from assistron.policies.training.state.demos import record_state_demos

    g = GROUPS[name]
    lo, hi = g["seeds"]
    t0 = time.time()
    summary = record_state_demos(
        Path(work) / name,
        range(lo, hi + 1),
        subtasks=g.get("subtasks"),
        randomization=g["randomization"],
        dart_noise=g["dart_noise"],
    )
    summary["wall_s"] = time.time() - t0
    summary["seeds_range"] = f"{lo}-{hi}"
    atomic_write_text((Path(work) / f"record_{name}.json"), json.dumps(summary, indent=2) + "\n")
    return summary


def record(work: Path, workers: int) -> dict[str, Any]:
    """Record every group (each resumes from the seeds already on disk)."""
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {n: pool.submit(_record_group, n, str(work)) for n in GROUPS}
        out = {n: f.result() for n, f in futures.items()}
    _log.info("recorded in %.0f s", time.time() - t0)
    return out


def train(
    work: Path,
    steps: int,
    max_minutes: float,
    batch_size: int,
    width: int,
    run: str = "run",
    export: Path = CHECKPOINT,
) -> dict[str, Any]:
    """Train on every group and export the inference checkpoint (default: the shipped one)."""
    from assistron.policies.state import StatePriorConfig
    from assistron.policies.training.state.demos import read_state_demos
    from assistron.policies.training.state.train import (
        StateTrainConfig,
        export_checkpoint,
        train_state_prior,
    )

    episodes = read_state_demos([work / n for n in GROUPS])
    tcfg = StateTrainConfig(steps=steps, batch_size=batch_size, max_minutes=max_minutes)
    cfg = StatePriorConfig(width=width)
    summary = train_state_prior(episodes, work / run, cfg, train_config=tcfg)
    export_checkpoint(work / run / "last.pt", export)
    return summary


def evaluate(work: Path) -> dict[str, Any]:
    """Closed-loop evaluation alone, the shipped embedded policy's protocol."""
    import torch

    from assistron.policies.state import StatePriorPolicy
    from assistron.policies.training.evaluate import EvalConfig, write_report
    from assistron.policies.training.state.evaluate import evaluate_state_prior

    torch.set_num_threads(1)
    shipped = json.loads(EMBEDDED_RESULTS.read_text())["meta"]["config"]
    cfg = EvalConfig(**shipped)
    policy = StatePriorPolicy.load(CHECKPOINT)
    report = evaluate_state_prior(policy, cfg)
    write_report(report, work / "eval.json")
    return asdict(report)


def latency(repeats: int = 50) -> dict[str, Any]:
    """One 10-step chunk through ``plan`` on one thread: unguided, posterior identity and VJP."""
    import gymnasium as gym
    import numpy as np
    import torch

    import assistron.sim
    from assistron.core.interfaces import ChunkRequest, Guidance
    from assistron.policies.state import StatePriorPolicy
    from assistron.sim.env import EnvConfig

    torch.set_num_threads(1)
    policy = StatePriorPolicy.load(CHECKPOINT)
    env = gym.make(
        assistron.sim.ENV_ID, config=EnvConfig(render_exterior=False, render_wrist=False)
    ).unwrapped
    obs, _ = env.reset(seed=0)
    env.close()
    qd = np.full(7, 0.1)
    cases = {
        "unguided": None,
        "posterior_identity": Guidance(qd),
        "posterior_vjp": Guidance(qd, params={"jacobian": "vjp"}),
    }
    out = {}
    for name, g in cases.items():
        gen = torch.Generator().manual_seed(0)
        req = ChunkRequest(obs, "open the drawer", g, generator=gen)
        for _ in range(3):
            policy.plan(req)
        ms = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            policy.plan(req)
            ms.append((time.perf_counter() - t0) * 1e3)
        out[name] = {"median_ms": statistics.median(ms), "p90_ms": sorted(ms)[int(0.9 * len(ms))]}
    load = [round(x, 2) for x in os.getloadavg()]
    return {"threads": 1, "repeats": repeats, "num_steps": 10, "load_average_1_5_15": load, **out}


def _table(per_subtask: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "success_rate",
        "approach_failures",
        "contact_failures",
        "other_failures",
        "reach_rate",
        "grasp_rate",
        "median_min_distance_m",
        "attempts",
    )
    return {n: {k: v.get(k) for k in keys} for n, v in per_subtask.items()}


def _notes(ev: dict[str, Any], emb: dict[str, Any]) -> list[str]:
    """What the measurement says, in words (numbers from the two reports)."""
    ps = ev["per_subtask"]
    seq, emb_seq = ev["sequence"]["mean_partial_success"], emb["sequence"]["mean_partial_success"]
    ok = {n: f"{v['successes']}/{v['attempts']}" for n, v in ps.items()}
    contact = sum(v["contact_failures"] for v in ps.values())
    approach = sum(v["approach_failures"] for v in ps.values())
    return [
        f"alone, per sub-task: {ok}; of its failures {contact} are at contact (reached, then "
        f"did not grasp / place) and {approach} at approach",
        "the paper's premise for a prior ('reaches well, fails at contact') holds where it "
        "fails (grape, toothpaste: reach rate >= 0.85, failures mostly contact), but this upper "
        "bound also succeeds alone on the drawer, the avocado and most markers, unlike the "
        "vision stand-in",
        f"whole sequence from reset: mean partial success {seq:.2f} (vision stand-in "
        f"{emb_seq:.2f}); a sub-task failed "
        "in the sequence leaves the next one a scene the per-sub-task protocol never shows",
        "the receptacles (box, cups) are not in object_poses: their positions are fixed on the "
        "evaluation table (fixture noise 0) but jittered 2-4 cm in the broad / DR training "
        "scenes; the prior cannot see them and can only place relative to where they usually are",
        "vision-stand-in numbers are from benchmarks/results/policy.json (its own run, earlier "
        "code); same EvalConfig, seeds and prompts",
        *SHIPPED_RUN_NOTES,
    ]


def report(work: Path, lat: dict[str, Any] | None, wall: dict[str, float]) -> dict[str, Any]:
    """Assemble ``benchmarks/results/state_prior.json``."""
    from assistron.policies.state import StatePriorPolicy
    from assistron.util.machine import cpu_name

    records = {n: json.loads((work / f"record_{n}.json").read_text()) for n in GROUPS}
    log = [json.loads(x) for x in (work / "run" / "train_log.jsonl").read_text().splitlines()]
    summary = json.loads((work / "run" / "summary.json").read_text())
    ev = json.loads((work / "eval.json").read_text())
    emb = json.loads(EMBEDDED_RESULTS.read_text())
    policy = StatePriorPolicy.load(CHECKPOINT)
    sha = hashlib.sha256(CHECKPOINT.read_bytes()).hexdigest()
    vals = [r for r in log if "val_loss" in r]
    out = {
        "what": (
            "PRIVILEGED-state flow-matching prior (rung (c) of the prior ladder): object poses + "
            "proprioception, the sub-task as language. An upper bound on the prior, NOT a VLA: "
            "no real policy sees the simulator's object poses."
        ),
        "checkpoint": str(CHECKPOINT.relative_to(ROOT)),
        "checkpoint_bytes": CHECKPOINT.stat().st_size,
        "checkpoint_sha256": sha,
        "policy_config": policy.config.to_dict(),
        "params": summary["params"],
        "demos": {
            n: {
                **{
                    k: r.get(k)
                    for k in (
                        "seeds_range",
                        "randomization",
                        "dart_noise",
                        "seeds",
                        "frames",
                        "saved",
                        "failed",
                        "absent",
                    )
                },
                "subtasks": GROUPS[n].get("subtasks", "all five"),
                "wall_s": r.get("wall_s"),
            }
            for n, r in records.items()
        },
        "demos_note": (
            "same seeds, scene distributions (mixed = every third seed the wide DR preset, the "
            "others RandomizationConfig.broad) and DART noise as the shipped embedded policy "
            "(benchmarks/results/policy_train.json), recorded without cameras by "
            "assistron.policies.training.state.demos.record_state_demos with today's scripted "
            "expert, so the counts differ a little from the embedded policy's recording; held-out "
            "seeds 0-19, 100-116, 200-216 are refused by the recorder"
        ),
        "train_config": log[0]["train_config"],
        "train": {
            "train_frames": summary["train_frames"],
            "val_frames": summary["val_frames"],
            "train_episodes": summary["train_episodes"],
            "val_episodes": summary["val_episodes"],
            "val_split": "10% of the recorded seeds (whole scenes) held out",
            "steps": summary["steps"],
            "initial_val_loss": summary["initial_val_loss"],
            "final_val_loss": summary["final_val_loss"],
            "final_train_loss": summary["final_train_loss"],
            "val_action_error": summary.get("val_action_error"),
            "stopped_early_by_time_budget": summary["stopped_early_by_time_budget"],
            "train_s": summary["train_s"],
            "data_prep_s": summary["data_prep_s"],
            "loss_note": (
                "flow-matching MSE over the executed 15 x 8 dims only (the padded dims have "
                "their exact velocity); the embedded policy's losses average over all 32 dims, "
                "so the numbers are not comparable"
            ),
            "val_curve": [
                {"step": r.get("step", 0), "train_loss": r.get("loss"), "val_loss": r["val_loss"]}
                for r in vals
            ],
        },
        "eval_config": ev["meta"]["config"],
        "eval_protocol_note": (
            "assistron.policies.training.evaluate.evaluate_policy with the EvalConfig of "
            "benchmarks/results/policy.json; the evaluator's POLICY_OBS_KEYS gains "
            "'object_poses' for this run (the prior needs it), nothing else differs"
        ),
        "eval": {
            "per_subtask": _table(ev["per_subtask"]),
            "sequence": {
                k: ev["sequence"][k]
                for k in ("seeds", "mean_partial_success", "subtask_completion_rate")
            },
            "wall_s": ev["meta"]["wall_s"],
            "episodes": ev["episodes"],
        },
        "embedded_vision_policy_same_protocol": {
            "source": "benchmarks/results/policy.json",
            "per_subtask": _table(emb["per_subtask"]),
            "sequence": {
                k: emb["sequence"][k]
                for k in ("seeds", "mean_partial_success", "subtask_completion_rate")
            },
        },
        "latency": lat,
        "hardware": f"{cpu_name()}, {os.cpu_count()} cores shared with other jobs, 1 torch thread",
        "wall_s": wall,
        "commands": [
            "nice -n 10 .venv/bin/python benchmarks/state_prior.py record   # resumable",
            "nice -n 10 .venv/bin/python benchmarks/state_prior.py train --steps 8000 "
            "--max-minutes 32",
            "nice -n 10 .venv/bin/python benchmarks/state_prior.py eval",
            "nice -n 10 .venv/bin/python benchmarks/state_prior.py latency",
            "nice -n 10 .venv/bin/python benchmarks/state_prior.py report",
        ],
        "notes": _notes(ev, emb),
    }
    atomic_write_text(RESULTS, json.dumps(out, indent=2, default=float) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("stage", choices=("record", "train", "eval", "latency", "report", "all"))
    p.add_argument("--work", type=Path, default=WORK)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--max-minutes", type=float, default=25.0)
    p.add_argument("--width", type=int, default=256, help="MLP width of the prior")
    p.add_argument("--run", default="run", help="training folder under --work")
    p.add_argument("--export", type=Path, default=CHECKPOINT, help="inference checkpoint")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    wall_path = args.work / "wall.json"
    args.work.mkdir(parents=True, exist_ok=True)
    wall = json.loads(wall_path.read_text()) if wall_path.exists() else {}
    stages = ("record", "train", "eval", "report") if args.stage == "all" else (args.stage,)
    lat = None
    for stage in stages:
        t0 = time.time()
        if stage == "record":
            record(args.work, args.workers)
        elif stage == "train":
            train(
                args.work,
                args.steps,
                args.max_minutes,
                args.batch_size,
                args.width,
                args.run,
                args.export,
            )
        elif stage in ("eval", "latency"):
            if stage == "eval":
                evaluate(args.work)
            lat = latency()
            atomic_write_text((args.work / "latency.json"), json.dumps(lat, indent=2) + "\n")
        else:
            if lat is None and (args.work / "latency.json").exists():
                lat = json.loads((args.work / "latency.json").read_text())
            report(args.work, lat, wall)
        if stage not in ("report", "latency"):
            wall[f"{stage}_s"] = time.time() - t0
            atomic_write_text(wall_path, json.dumps(wall, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
