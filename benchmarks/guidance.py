"""Guidance benchmark: posterior fidelity on closed-form priors, and the cost of one guided step.

    .venv/bin/python benchmarks/guidance.py [--quick] [--out benchmarks/results/guidance.json]

Part 1 runs identity guidance (the paper), VJP guidance, linear blending and diffusion assistance
from the same noise on priors whose exact posterior is known, across sigma_u and num_steps, and
sweeps the identity clamp ``max_weight``. Part 2 times one guidance step against one velocity
evaluation of a pi0-shaped action expert (a transformer over the H action tokens that
cross-attends to a cached observation prefix) on this machine's CPU threads, side by side.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn

from assistron.core import guidance
from assistron.core.priors import bimodal_prior, gaussian_prior
from assistron.experiments.fidelity import MethodConfig, fidelity, mode_shares, run_methods
from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
COMPONENT_STD = 0.35


def priors():
    narrow = gaussian_prior(torch.tensor([0.4, -0.3]), torch.tensor([0.5, 0.3]), shape=(2,))
    wide = gaussian_prior(torch.tensor([0.0, 0.5]), torch.tensor([1.0, 2.0]), shape=(2,))
    return {
        "gaussian_narrow (std 0.5/0.3)": (narrow, torch.tensor([1.2, 0.4])),
        "gaussian_wide (std 1/2)": (wide, torch.tensor([1.5, -1.0])),
        "bimodal (+-2, std 0.35)": (bimodal_prior(2.0, COMPONENT_STD), torch.tensor([1.6, 0.3])),
    }


def fidelity_table(num_samples: int, steps_list, sigmas) -> list[dict]:
    rows = []
    for prior_name, (prior, u) in priors().items():
        u = u.to(torch.float64)
        noise = torch.randn(
            num_samples,
            *prior.shape,
            dtype=torch.float64,
            generator=torch.Generator().manual_seed(0),
        )
        for sigma in sigmas:
            post = prior.posterior(u, sigma)
            for steps in steps_list:
                samples = run_methods(prior, u, sigma, noise, MethodConfig(num_steps=steps))
                if prior_name.startswith("bimodal"):
                    # a mixture has no single prior std: also give VJP the component std
                    local = MethodConfig(num_steps=steps, prior_std=COMPONENT_STD)
                    samples["vjp (component std)"] = run_methods(
                        prior, u, sigma, noise, local, methods=("vjp",)
                    )["vjp"]
                for method, x in samples.items():
                    row = {"prior": prior_name, "sigma_u": sigma, "num_steps": steps}
                    row["method"] = method
                    row.update(fidelity(x, post))
                    if prior_name.startswith("bimodal"):
                        row.update(mode_shares(x))
                    rows.append(row)
    return rows


def clamp_sweep(num_samples: int, steps_list, clamps) -> list[dict]:
    prior, u = priors()["gaussian_narrow (std 0.5/0.3)"]
    u = u.to(torch.float64)
    sigma = 0.1
    post = prior.posterior(u, sigma)
    noise = torch.randn(
        num_samples, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1)
    )
    rows = []
    std = prior.std()
    for jacobian, clamp_list in (("identity", clamps), ("vjp", (5.0, None))):
        for clamp in clamp_list:
            for steps in steps_list:
                x = guidance.guided_sample(
                    prior.velocity,
                    noise,
                    u,
                    sigma,
                    steps,
                    jacobian,
                    clamp,
                    prior_std=(std if jacobian == "vjp" else 1.0),
                )
                row = {"jacobian": jacobian, "max_weight": "none" if clamp is None else clamp}
                row.update({"num_steps": steps, "sigma_u": sigma, **fidelity(x, post)})
                rows.append(row)
    return rows


class ActionExpert(nn.Module):
    """pi0-shaped action expert: self-attention over H action tokens + cross-attention to a
    cached prefix (image + language tokens), with a time embedding. Width and depth are scaled
    down from pi0's Gemma-300M expert so it runs on a CPU; ``dims`` is pi0.5's 32."""

    def __init__(self, width: int, depth: int, heads: int, horizon=15, dims=32, prefix=256):
        super().__init__()
        self.inp = nn.Linear(dims, width)
        self.time = nn.Sequential(nn.Linear(64, width), nn.SiLU(), nn.Linear(width, width))
        layer = nn.TransformerDecoderLayer(width, heads, 4 * width, dropout=0.0, batch_first=True)
        self.blocks = nn.TransformerDecoder(layer, depth)
        self.out = nn.Linear(width, dims)
        self.register_buffer("prefix", torch.randn(1, prefix, width) * 0.1)
        self.register_buffer("freqs", torch.exp(torch.linspace(0, math.log(1000), 32)))

    def velocity(self, a_t: torch.Tensor, t: float) -> torch.Tensor:
        batch = a_t.reshape(-1, *a_t.shape[-2:])
        ang = torch.as_tensor(t, dtype=batch.dtype) * self.freqs
        temb = self.time(torch.cat([ang.sin(), ang.cos()]))
        x = self.inp(batch) + temb
        x = self.blocks(x, self.prefix.expand(batch.shape[0], -1, -1))
        return self.out(x).reshape(a_t.shape)


def median_time(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def overhead(width: int, depth: int, heads: int, reps: int) -> dict:
    torch.manual_seed(0)
    net = ActionExpert(width, depth, heads).eval()
    params = sum(p.numel() for p in net.parameters())
    a = torch.randn(15, 32)
    u = torch.randn(15, 32)
    sigma = guidance.chunk_sigma_u(15, 32, 0.1, measured_dims=7)
    m = guidance.Measurement.make(u, sigma)
    ident = guidance.guided_velocity(net.velocity, m, None, "identity")
    vjp = guidance.guided_velocity(net.velocity, m, None, "vjp")
    t = 0.4
    with torch.inference_mode():
        for _ in range(5):
            net.velocity(a, t)
            ident(a, t)
    # interleave the measurements so drift in machine load hits all of them alike
    plain_t, ident_t, term_t = [], [], []
    v = net.velocity(a, t).detach()
    a1_hat = a + (1 - t) * v
    w = guidance.guidance_weight(t)
    with torch.inference_mode():
        for _ in range(reps):
            plain_t.append(median_time(lambda: net.velocity(a, t), 1))
            ident_t.append(median_time(lambda: ident(a, t), 1))
            term_t.append(median_time(lambda: w * m.residual(a1_hat, t), 5))
    vjp_t = [median_time(lambda: vjp(a, t), 1) for _ in range(max(5, reps // 4))]
    plain = statistics.median(plain_t)
    return {
        "network": f"ActionExpert width={width} depth={depth} heads={heads}",
        "params_million": round(params / 1e6, 2),
        "velocity_ms": plain * 1e3,
        "identity_step_ms": statistics.median(ident_t) * 1e3,
        "guidance_term_us": statistics.median(term_t) * 1e6,
        "identity_overhead_pct": 100 * statistics.median(term_t) / plain,
        "identity_overhead_pct_wallclock": 100 * (statistics.median(ident_t) - plain) / plain,
        "vjp_step_ms": statistics.median(vjp_t) * 1e3,
        "vjp_overhead_pct": 100 * (statistics.median(vjp_t) - plain) / plain,
    }


def print_table(title: str, rows: list[dict], keys: list[str]) -> None:
    print(f"\n{title}")
    print(" | ".join(f"{k:>14}" for k in keys))
    for row in rows:
        cells = []
        for k in keys:
            v = row.get(k, "")
            cells.append(f"{v:>14.3f}" if isinstance(v, float) else f"{v!s:>14}")
        print(" | ".join(cells))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer samples and repetitions")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/guidance.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    n = 2000 if args.quick else 10000
    reps = 30 if args.quick else 200

    steps_list = (10, 50, 200)
    rows = fidelity_table(n, steps_list, sigmas=(0.01, 0.1, 1.0))
    sweep = clamp_sweep(n, steps_list, clamps=(1.0, 5.0, 20.0, 100.0))
    cost = [overhead(256, 4, 4, reps), overhead(512, 8, 8, max(10, reps // 4))]

    keys = ["prior", "sigma_u", "num_steps", "method", "mean_err_over_std", "std_ratio"]
    print_table("Posterior fidelity (mean error in posterior stds; std ratio)", rows, keys)
    print_table(
        "Clamp sweep (gaussian_narrow, sigma_u=0.1)",
        sweep,
        ["jacobian", "max_weight", "num_steps", "mean_err_over_std", "std_ratio"],
    )
    print_table(
        f"Cost of one guided step on {args.threads} CPU threads ({cpu_name()})",
        cost,
        [
            "params_million",
            "velocity_ms",
            "guidance_term_us",
            "identity_overhead_pct",
            "vjp_step_ms",
            "vjp_overhead_pct",
        ],
    )
    result = {
        "hardware": {
            "cpu": cpu_name(),
            "torch_threads": args.threads,
            "logical_cpus": os.cpu_count(),
            "torch": torch.__version__,
            "python": sys.version.split()[0],
        },
        "samples_per_cell": n,
        "fidelity": rows,
        "identity_clamp_sweep": sweep,
        "step_cost": cost,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
