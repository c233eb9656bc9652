"""CPU latency of the embedded policy: prefix encoding and one 10-step chunk, unguided and guided.

Measures, per intra-op thread count: ``encode`` (images + state + cached prompt -> prefix
cache), one 10-step Euler chunk unguided (:func:`assistron.core.flow.sample`), with the paper's
identity-Jacobian guidance and with exact-VJP guidance
(:func:`assistron.core.guidance.guided_sample`).
Target (task brief): <= 30 ms for one 10-step chunk on 2 cores. Prints a table and writes
``benchmarks/results/policy_latency.json``.

    .venv/bin/python benchmarks/policy.py [--checkpoint PATH] [--repeats 50] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from assistron.core.flow import sample
from assistron.core.guidance import guided_sample
from assistron.policies.embedded import (
    DEFAULT_CHECKPOINT,
    EmbeddedPolicy,
    EmbeddedPolicyConfig,
    count_parameters,
)
from assistron.util.files import atomic_write_text

RESULTS = Path(__file__).resolve().parent / "results" / "policy_latency.json"


def _policy(checkpoint: Path | None) -> tuple[EmbeddedPolicy, str]:
    path = checkpoint or (DEFAULT_CHECKPOINT if DEFAULT_CHECKPOINT.exists() else None)
    if path is not None:
        path = Path(path).resolve()
        shown = path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path
        return EmbeddedPolicy.load(path), str(shown)
    torch.manual_seed(0)
    policy = EmbeddedPolicy(EmbeddedPolicyConfig())
    with torch.no_grad():  # zero-initialised layers would skip work the trained net does
        for p in policy.model.parameters():
            p.add_(0.02 * torch.randn_like(p))
    return policy.eval_mode(), "random init (default config)"


def _time_ms(fn, repeats: int) -> dict[str, float]:
    for _ in range(3):
        fn()
    samples, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    samples.sort()
    return {
        "median_ms": statistics.median(samples),
        "p90_ms": samples[int(0.9 * (len(samples) - 1))],
        "min_ms": samples[0],
        # CPU time of this process (all its threads): on a loaded machine the wall time also
        # counts time spent waiting for a core, the CPU time does not.
        "median_cpu_ms": statistics.median(cpu),
    }


def run(checkpoint: Path | None, repeats: int, threads: list[int], steps: int) -> dict:
    """All measurements as a dict."""
    policy, source = _policy(checkpoint)
    rng = np.random.default_rng(0)
    hw = policy.processor.image_hw or (224, 224)
    obs = {
        "exterior_image": rng.integers(0, 256, (*hw, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (*hw, 3), dtype=np.uint8),
        "joint_position": np.zeros(7, np.float32),
        "gripper_position": np.zeros(1, np.float32),
    }
    prompt = "open the drawer"
    policy.encode(obs, prompt)  # loads the text encoder and caches the prompt embedding
    lay = policy.layout
    noise = torch.randn(lay.horizon, lay.action_dim, generator=torch.Generator().manual_seed(0))
    u_n, sigma_n = policy.normalize_measurement(np.full(8, 0.2, np.float32), 0.05)
    sigma_n[:, 7] = math.inf  # the user does not measure the gripper (Algorithm 1)
    rows = []
    for n in threads:
        torch.set_num_threads(n)
        feats = policy.encode(obs, prompt)
        vf = policy.velocity_fn(feats)

        def unguided(vf=vf):
            with torch.no_grad():
                return sample(vf, noise, num_steps=steps)

        def identity(vf=vf):
            with torch.no_grad():
                return guided_sample(vf, noise, u_n, sigma_n, steps, jacobian="identity")

        def vjp(vf=vf):
            return guided_sample(vf, noise, u_n, sigma_n, steps, jacobian="vjp")

        row = {
            "threads": n,
            "encode": _time_ms(lambda: policy.encode(obs, prompt), repeats),
            "chunk_unguided": _time_ms(unguided, repeats),
            "chunk_identity_guidance": _time_ms(identity, repeats),
            "chunk_vjp_guidance": _time_ms(vjp, repeats),
        }
        rows.append(row)
    return {
        "policy": source,
        "params": count_parameters(policy.model),
        "num_steps": steps,
        "repeats": repeats,
        "torch": torch.__version__,
        "cpu": platform.processor() or platform.machine(),
        "load_average_1min": os.getloadavg()[0],
        "cores": os.cpu_count(),
        "note": "shared dev machine; intra-op threads as listed; wall and CPU time per call",
        "results": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--num-steps", type=int, default=10)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    out = run(args.checkpoint, args.repeats, args.threads, args.num_steps)
    print(
        f"embedded policy ({out['policy']}), {out['params']:,} params, "
        f"{out['num_steps']} Euler steps, median wall / p90 wall / median CPU ms, "
        f"load average {out['load_average_1min']:.1f} on {out['cores']} cores"
    )
    print(f"{'threads':>7} {'encode':>20} {'unguided':>20} {'identity':>20} {'vjp':>20}")
    for r in out["results"]:
        cells = [
            r[k]
            for k in ("encode", "chunk_unguided", "chunk_identity_guidance", "chunk_vjp_guidance")
        ]
        text = [
            f"{c['median_ms']:>7.1f}/{c['p90_ms']:>5.1f}/{c['median_cpu_ms']:>5.1f}" for c in cells
        ]
        print(f"{r['threads']:>7} " + " ".join(text))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
