"""Cost of posterior guidance inside LeRobot's pi0.5 loop, side by side with the unguided chunk.

    .venv/bin/python benchmarks/lerobot_guidance.py [--repeats 40] [--threads 1]
        [--out benchmarks/results/lerobot_guidance.json]

On the tiny random pi0.5 (lerobot's real ``PI05Policy``, two-layer towers; see
``assistron.testing.lerobot``) on this machine's CPU. Three levels, interleaved round by
round in a rotating order so drift in machine load hits every mode alike:

* ``chunk``: lerobot's ``predict_action_chunk`` on a preprocessed batch -- unguided, or with
  Assistron's denoiser (identity / VJP Jacobian) in its RTC hook;
* ``plan``: ``LeRobotFlowPolicy.plan`` end to end (preprocessor, noise, chunk, postprocessor);
* ``guidance term``: what identity guidance adds to one chunk of any policy, on a velocity that
  costs nothing: its once-per-chunk setup (normalizing the command) and its 10 steps.

Overheads: medians of the per-round ratios guided / unguided (wall, process CPU time), and the
ratio of the fastest CPU times (least disturbed by other jobs on a shared machine). The tiny
model's network is far cheaper than pi0.5's, so the guidance term's share of a real chunk is
smaller still (``benchmarks/gpu_pi05.py`` times the full-size model on a GPU).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from assistron.core.guidance import Measurement
from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.policies.lerobot import PosteriorDenoiser
from assistron.testing.lerobot import tiny_pi05
from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
PROMPT = "open the drawer"
QD = np.array([0.3, -0.2, 0.1, 0.05, 0.4, -0.1, 0.2])
MODES = ("unguided", "identity", "vjp")
OVERHEADS = ("overhead_pct", "overhead_cpu_pct", "overhead_min_cpu_pct")


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall ms, process CPU ms) of one call."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3


def summary(samples: list[tuple[float, float]]) -> dict:
    wall = sorted(s[0] for s in samples)
    return {
        "median_ms": statistics.median(wall),
        "p10_ms": wall[int(0.1 * (len(wall) - 1))],
        "p90_ms": wall[int(0.9 * (len(wall) - 1))],
        "median_cpu_ms": statistics.median(s[1] for s in samples),
        "min_cpu_ms": min(s[1] for s in samples),
    }


def observation() -> dict:
    rng = np.random.default_rng(0)
    return {
        "exterior_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "joint_position": rng.uniform(-1, 1, 7).astype(np.float32),
        "gripper_position": np.array([0.0], np.float32),
    }


def callables(policy, steps: int) -> dict[str, dict[str, Callable[[], object]]]:
    """mode -> level -> the call to time (a fresh denoiser per chunk, as ``plan`` builds)."""
    obs, eps = observation(), torch.randn(50, 32, generator=torch.Generator().manual_seed(1))
    batch = policy.encode(obs, PROMPT)
    out: dict[str, dict[str, Callable[[], object]]] = {}
    for mode in MODES:
        guidance = None if mode == "unguided" else Guidance(QD, 0.005, params={"jacobian": mode})
        request = ChunkRequest(obs, PROMPT, guidance, steps, noise=eps)

        def chunk(mode=mode, request=request):
            if mode == "unguided":
                return policy.sample(batch, eps[None], steps)
            m = Measurement.make(*policy.normalized_guidance(request))
            return policy.sample(batch, eps[None], steps, PosteriorDenoiser(m, mode))

        out[mode] = {"chunk": chunk, "plan": lambda request=request: policy.plan(request)}
    return out


def guidance_term(policy, steps: int, repeats: int) -> dict:
    """What identity guidance adds to one chunk, on a free velocity: ``setup`` (the command ->
    normalized ``u``, ``Sigma_u`` and the denoiser, once per chunk) and ``steps`` (the
    ``steps`` denoise_step calls)."""
    request = ChunkRequest(observation(), PROMPT, Guidance(QD, 0.005))
    x, v = torch.randn(1, 50, 32), torch.randn(1, 50, 32)
    times = [1.0 + i * (-1.0 / steps) for i in range(steps)]

    def setup():
        return PosteriorDenoiser(Measurement.make(*policy.normalized_guidance(request)))

    denoiser = setup()

    def guided_steps():
        for s in times:
            denoiser.denoise_step(x, None, None, s, lambda x_t: v)

    for _ in range(5):
        setup(), guided_steps()
    return {
        "setup": summary([timed(setup) for _ in range(repeats)]),
        "steps": summary([timed(guided_steps) for _ in range(repeats)]),
    }


def run(repeats: int, steps: int) -> dict:
    policy = tiny_pi05(seed=0)
    calls = callables(policy, steps)
    for _ in range(3):  # warm-up
        for levels in calls.values():
            for fn in levels.values():
                fn()
    samples = {m: {lvl: [] for lvl in ("chunk", "plan")} for m in MODES}
    load_before = os.getloadavg()[0]
    for r in range(repeats):  # rotate the order: no mode always runs first
        order = MODES[r % 3 :] + MODES[: r % 3]
        for level in ("chunk", "plan"):
            for mode in order:
                samples[mode][level].append(timed(calls[mode][level]))
    load_after = os.getloadavg()[0]
    result = {m: {lvl: summary(s) for lvl, s in levels.items()} for m, levels in samples.items()}
    for mode in ("identity", "vjp"):
        for level in ("chunk", "plan"):
            pairs = list(zip(samples[mode][level], samples["unguided"][level], strict=True))
            for i, key in ((0, "overhead_pct"), (1, "overhead_cpu_pct")):
                ratio = statistics.median(g[i] / u[i] for g, u in pairs)
                result[mode][level][key] = 100 * (ratio - 1)
            best = result[mode][level]["min_cpu_ms"] / result["unguided"][level]["min_cpu_ms"]
            result[mode][level]["overhead_min_cpu_pct"] = 100 * (best - 1)
    term = guidance_term(policy, steps, 10 * repeats)
    plain = result["unguided"]["chunk"]
    for part in term.values():
        part["share_of_unguided_chunk_pct"] = 100 * part["median_ms"] / plain["median_ms"]
        part["share_of_unguided_chunk_cpu_pct"] = (
            100 * part["median_cpu_ms"] / plain["median_cpu_ms"]
        )
    params = sum(p.numel() for p in policy.policy.parameters())
    return {
        "modes": result,
        "identity_guidance_term": term,
        "model": {
            "policy": "tiny random lerobot PI05Policy (two-layer Gemma towers 64/32, "
            "one-layer SigLIP, 32 x 32 views)",
            "params_million": round(params / 1e6, 1),
            "chunk": [50, 32],
            "num_steps": steps,
            "views": 2,
        },
        "load_average_1min": [load_before, load_after],
    }


def print_table(out: dict) -> None:
    head = ["mode", "level", "median ms", "p90 ms", "cpu ms", "overhead", "cpu", "min cpu"]
    print("\n" + " ".join(f"{h:>12}" for h in head))
    for mode, levels in out["modes"].items():
        for level, r in levels.items():
            cells = [mode, level]
            cells += [f"{r[k]:.2f}" for k in ("median_ms", "p90_ms", "median_cpu_ms")]
            cells += [f"{r[k]:+.1f}%" if k in r else "" for k in OVERHEADS]
            print(" ".join(f"{c:>12}" for c in cells))
    for name, part in out["identity_guidance_term"].items():
        print(
            f"identity guidance {name} of one chunk: {part['median_cpu_ms'] * 1e3:.0f} us CPU = "
            f"{part['share_of_unguided_chunk_cpu_pct']:.2f}% of the unguided tiny chunk's CPU time"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    parser.add_argument("--num-steps", type=int, default=10)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks/results/lerobot_guidance.json"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = run(args.repeats, args.num_steps)
    out["hardware"] = {
        "cpu": cpu_name(),
        "torch_threads": args.threads,
        "logical_cpus": os.cpu_count(),
        "torch": torch.__version__,
        "python": sys.version.split()[0],
        "note": "shared dev machine (other jobs running); wall and process CPU time per call",
    }
    from importlib.metadata import version

    out["hardware"]["lerobot"] = version("lerobot")
    out["repeats"] = args.repeats
    print(f"LeRobot pi0.5 (tiny, random) on {args.threads} CPU thread(s) of {cpu_name()}")
    print_table(out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
