"""Chunk latency of a full-size pi0.5 in LeRobot, guided (identity, VJP) vs unguided, on a GPU.

    .venv/bin/python benchmarks/gpu_pi05.py [--repeats 20] [--out benchmarks/results/gpu_pi05.json]
    .venv/bin/python benchmarks/gpu_pi05.py --tiny      # CPU smoke check (tiny random pi0.5)

The model is lerobot's ``PI05Policy`` at full size (PaliGemma 2B + Gemma 300M action expert,
bfloat16) with random weights (``assistron.testing.lerobot.random_pi05``: no download; the
latency does not depend on the weights). Two 224 x 224 views, a 200-token prompt, chunks of
50 x 32, 10 Euler steps. Per mode, interleaved in a rotating order: ``chunk`` =
``predict_action_chunk`` on a preprocessed batch (with Assistron's denoiser in its RTC hook for
identity / VJP), ``plan`` = ``LeRobotFlowPolicy.plan`` end to end, and the identity guidance
term of one chunk alone. Anchor: pi0.5 unguided at 29.2 ms on an RTX 4090 with a Triton
implementation (not lerobot's eager PyTorch; compare ratios, not absolute times).
Built to finish in a few minutes on one GPU (about 7 GB of bfloat16 weights).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import numpy as np
import torch

from assistron.core.guidance import Measurement
from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.policies.lerobot import PosteriorDenoiser
from assistron.testing.lerobot import random_pi05, tiny_pi05
from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
PROMPT = "open the drawer"
QD = np.array([0.3, -0.2, 0.1, 0.05, 0.4, -0.1, 0.2])
MODES = ("unguided", "identity", "vjp")
ANCHOR = {"unguided_ms": 29.2, "hardware": "NVIDIA RTX 4090", "implementation": "Triton"}


def log(msg: str) -> None:
    print(msg, flush=True)


def timer(device: torch.device) -> Callable[[Callable[[], object]], float]:
    def timed(fn: Callable[[], object]) -> float:
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return (time.perf_counter() - t0) * 1e3

    return timed


def summary(ms: list[float]) -> dict:
    s = sorted(ms)
    return {
        "median_ms": statistics.median(s),
        "p10_ms": s[int(0.1 * (len(s) - 1))],
        "p90_ms": s[int(0.9 * (len(s) - 1))],
        "min_ms": s[0],
    }


def observation() -> dict:
    rng = np.random.default_rng(0)
    return {
        "exterior_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "joint_position": rng.uniform(-1, 1, 7).astype(np.float32),
        "gripper_position": np.array([0.0], np.float32),
    }


def callables(policy, steps: int) -> dict[tuple[str, str], Callable[[], object]]:
    """(mode, level) -> the call to time (a fresh denoiser per chunk, as ``plan`` builds)."""
    obs = observation()
    eps = torch.randn(1, 50, 32, generator=torch.Generator().manual_seed(1)).to(policy.device)
    batch = policy.encode(obs, PROMPT)
    out = {}
    for mode in MODES:
        guidance = None if mode == "unguided" else Guidance(QD, 0.005, params={"jacobian": mode})
        request = ChunkRequest(obs, PROMPT, guidance, steps, noise=eps[0])
        m = None
        if guidance is not None:
            u, sigma = policy.normalized_guidance(request)
            m = Measurement.make(u.to(eps), sigma.to(eps))

        def chunk(mode=mode, m=m):
            denoiser = None if m is None else PosteriorDenoiser(m, mode)
            return policy.sample(batch, eps, steps, denoiser)

        out[mode, "chunk"] = chunk
        out[mode, "plan"] = lambda request=request: policy.plan(request)
    return out


def guidance_term(policy, steps: int, repeats: int, timed) -> dict:
    """Identity guidance steps of one chunk on a free velocity (``steps`` denoise_step calls;
    the once-per-chunk setup runs on the CPU and is inside the ``plan`` level)."""
    request = ChunkRequest(observation(), PROMPT, Guidance(QD, 0.005))
    x = torch.randn(1, 50, 32, device=policy.device)
    v = torch.randn_like(x)
    u, sigma = policy.normalized_guidance(request)
    m = Measurement.make(u.to(x), sigma.to(x))
    times = [1.0 + i * (-1.0 / steps) for i in range(steps)]

    def one_chunk():
        denoiser = PosteriorDenoiser(m, "identity")
        for s in times:
            denoiser.denoise_step(x, None, None, s, lambda x_t: v)

    for _ in range(5):
        one_chunk()
    return summary([timed(one_chunk) for _ in range(repeats)])


def measure(policy, steps: int, repeats: int, warmup: int) -> dict:
    timed = timer(policy.device)
    calls = callables(policy, steps)
    for _ in range(warmup):
        for fn in calls.values():
            fn()
    samples: dict[tuple[str, str], list[float]] = {key: [] for key in calls}
    for r in range(repeats):
        order = MODES[r % 3 :] + MODES[: r % 3]
        for level in ("chunk", "plan"):
            for mode in order:
                samples[mode, level].append(timed(calls[mode, level]))
    out: dict = {mode: {} for mode in MODES}
    for (mode, level), ms in samples.items():
        out[mode][level] = summary(ms)
        if mode != "unguided":
            base = samples["unguided", level]
            ratio = statistics.median(g / u for g, u in zip(ms, base, strict=True))
            out[mode][level]["overhead_pct"] = 100 * (ratio - 1)
    term = guidance_term(policy, steps, 10 * repeats, timed)
    term["share_of_unguided_chunk_pct"] = (
        100 * term["median_ms"] / out["unguided"]["chunk"]["median_ms"]
    )
    return {"modes": out, "identity_guidance_steps": term}


def hardware(device: torch.device) -> dict:
    info = {
        "device": str(device),
        "cpu": cpu_name(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "lerobot": version("lerobot"),
        "python": sys.version.split()[0],
    }
    if device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(device)
        info["peak_memory_gb"] = round(torch.cuda.max_memory_allocated(device) / 2**30, 2)
    return info


def print_table(out: dict) -> None:
    print(f"\n{'mode':>9} {'level':>6} {'median ms':>10} {'p10':>8} {'p90':>8} {'overhead':>9}")
    for mode, levels in out["modes"].items():
        for level, r in levels.items():
            over = f"{r['overhead_pct']:+.1f}%" if "overhead_pct" in r else ""
            print(
                f"{mode:>9} {level:>6} {r['median_ms']:>10.2f} {r['p10_ms']:>8.2f} "
                f"{r['p90_ms']:>8.2f} {over:>9}"
            )
    term = out["identity_guidance_steps"]
    print(
        f"identity guidance steps of one chunk: {term['median_ms']:.3f} ms = "
        f"{term['share_of_unguided_chunk_pct']:.2f}% of the unguided chunk"
    )
    print(
        f"anchor: {ANCHOR['unguided_ms']} ms unguided, {ANCHOR['hardware']}, "
        f"{ANCHOR['implementation']}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="tiny random pi0.5 on the CPU")
    parser.add_argument("--device", default=None, help="default: cuda (cpu with --tiny)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--num-steps", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    out_help = "default: results/gpu_pi05.json (with --tiny, nothing unless asked)"
    parser.add_argument("--out", type=Path, default=None, help=out_help)
    args = parser.parse_args(argv)
    device = torch.device(args.device or ("cpu" if args.tiny else "cuda"))
    torch.set_num_threads(args.threads)
    if device.type == "cuda" and not torch.cuda.is_available():
        log("no CUDA device here: run on a GPU machine, or pass --tiny for a CPU smoke check")
        return 2
    t0 = time.perf_counter()
    if args.tiny:
        policy = tiny_pi05(seed=0, device=str(device))
    else:
        policy = random_pi05(seed=0, device=str(device), dtype=torch.bfloat16)
    build_s = time.perf_counter() - t0
    log(f"built {'tiny' if args.tiny else 'full-size'} pi0.5 on {device} in {build_s:.1f} s")
    out = measure(policy, args.num_steps, args.repeats, args.warmup)
    out.update(
        hardware=hardware(device),
        build_s=build_s,
        repeats=args.repeats,
        anchor=ANCHOR,
        model={
            "policy": "tiny random pi0.5" if args.tiny else "full-size random pi0.5 (bf16)",
            "params_billion": sum(p.numel() for p in policy.policy.parameters()) / 1e9,
            "chunk": [50, 32],
            "num_steps": args.num_steps,
            "views": 2,
            "prompt_tokens": int(policy.policy.config.tokenizer_max_length),
        },
    )
    print_table(out)
    path = args.out or (None if args.tiny else ROOT / "benchmarks/results/gpu_pi05.json")
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(out, indent=2))
        log(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
