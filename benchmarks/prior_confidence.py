"""How confident is the prior where ASSIST stalls, and how far does guidance move it?

The isolated case of the science issue: user00 of the seed-100 population on scene seed 100,
drawer then grape, Assistron, 150 s cut. At the ASSIST ticks where the user commands, this
keeps the observation and the user's joint-velocity command, then for each such state:

* **spread**: the standard deviation of the prior's own chunks over ``--draws`` noise draws
  (normalized units, executed joint dims, averaged over the horizon), against the user's
  ``sqrt(Sigma_u)`` in the same normalized units;
* **pull**: how far the guided chunk's mean (over the same draws) moves from the unguided mean
  toward the user's command ``u`` (fraction of the gap closed, first 8 steps, joint dims), for
  the identity (paper) and VJP Jacobians and a sweep of ``Sigma_u``.

Writes ``benchmarks/results/prior_confidence.json``; ``--plot A.json B.json ...`` draws the
fraction closed against ``Sigma_u`` for finished results into one figure.

    .venv/bin/python benchmarks/prior_confidence.py [--policy embedded] [--draws 32]
    .venv/bin/python benchmarks/prior_confidence.py --plot benchmarks/results/prior_confidence*.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
SIGMAS = (5e-2, 5e-3, 5e-4, 5e-5)


def collect_states(policy_spec: str | None, max_states: int) -> list[dict]:
    """Run the isolated case; keep (observation, prompt, u) at commanding ASSIST ticks."""
    from assistron.assembly.system import Models
    from assistron.core.interfaces import Mode
    from assistron.experiments.harness import EpisodeSpec, build_episode
    from assistron.users.profiles import population

    user = population(17, seed=100)[0]
    spec = EpisodeSpec(
        "assistron", user, 100, ("open_drawer", "grape_in_drawer"), time_limit_s=150.0
    )
    system = build_episode(spec, Models(policy=policy_spec))
    states, seen = [], 0
    try:
        loop = system.loop
        loop.reset(seed=spec.seed)
        while not loop.done and len(loop.records) < 150 * 15:
            obs = loop.obs
            keep = {
                k: np.array(obs[k])
                for k in (
                    "exterior_image",
                    "wrist_image",
                    "joint_position",
                    "gripper_position",
                    "object_poses",
                )
            }
            rec = loop.step()
            if rec.mode is Mode.ASSIST and rec.user_qd is not None:
                seen += 1
                if seen % 15 == 1 and len(states) < max_states:
                    states.append(
                        {
                            "obs": keep,
                            "prompt": rec.prompt,
                            "u": rec.user_qd,
                            "t": rec.t,
                            "subtask": system.user.subtask,
                        }
                    )
    finally:
        system.close()
    return states


def draws_of(policy, state: dict, guidance, n: int, seed: int) -> np.ndarray:
    """``n`` chunks (normalized space is not exposed by ``plan``; robot units here)."""
    from assistron.core.interfaces import ChunkRequest

    gen = torch.Generator().manual_seed(seed)
    return np.stack(
        [
            policy.plan(ChunkRequest(state["obs"], state["prompt"], guidance, generator=gen))
            for _ in range(n)
        ]
    )


def analyse(policy, state: dict, draws: int) -> dict:
    from assistron.core.interfaces import Guidance

    scale = np.asarray(policy.measurement_normalizer.scale, dtype=float)[:7]
    prior = draws_of(policy, state, None, draws, 0)[:, :, :7]  # (n, H, 7) rad/s
    spread_n = float(np.mean(prior.std(axis=0) * scale))  # normalized units
    u = np.asarray(state["u"], dtype=float)
    mean0 = prior[:, :8].mean(axis=0)
    gap0 = float(np.linalg.norm(mean0 - u))
    out = {
        "t": state["t"],
        "subtask": state["subtask"],
        "spread_normalized": spread_n,
        "u_norm_rad_s": float(np.linalg.norm(u)),
        "gap_unguided_rad_s": gap0,
        "pull": {},
    }
    for jac in ("identity", "vjp"):
        for s2 in SIGMAS:
            g = Guidance(u, s2, params={"jacobian": jac})
            guided = draws_of(policy, state, g, draws, 0)[:, :8, :7].mean(axis=0)
            moved = (gap0 - float(np.linalg.norm(guided - u))) / gap0 if gap0 > 0 else 0.0
            sigma_n = float(np.sqrt(s2) * scale.mean())
            out["pull"][f"{jac} {s2:g}"] = {"fraction_closed": moved, "sigma_u_normalized": sigma_n}
    return out


def plot(paths: list[Path], out: Path) -> None:
    """Median fraction of the gap to ``u`` a guided chunk closes, against ``Sigma_u``, per
    Jacobian and result file; the exact-Gaussian fraction for the measured spread beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for path, marker in zip(paths, "osd^v", strict=False):
        r = json.loads(Path(path).read_text())
        closed, spread = (
            r["summary"]["fraction_closed_median"],
            r["summary"]["spread_normalized_median"],
        )
        for jac, style in (("identity", "-"), ("vjp", "--")):
            xs = [float(k.split()[1]) for k in closed if k.startswith(jac)]
            ys = [closed[f"{jac} {x:g}"] for x in xs]
            ax.semilogx(xs, ys, style, marker=marker, label=f"{r['policy']}: {jac}")
        # sqrt(Sigma_u) in normalized units scales with sqrt(Sigma_u): from the default 0.005
        scale = r["summary"]["sigma_u_default_normalized"] ** 2 / 5e-3
        xs = np.logspace(np.log10(min(SIGMAS)), np.log10(max(SIGMAS)), 50)
        ax.semilogx(
            xs,
            spread**2 / (spread**2 + scale * xs),
            ":",
            color="gray",
            label=f"{r['policy']}: exact Gaussian, measured spread",
        )
    ax.axvline(5e-3, color="k", lw=0.6)
    ax.set_xlabel("Sigma_u (rad/s)^2 (default 0.005: vertical line)")
    ax.set_ylabel("fraction of the gap to u closed")
    ax.set_title("Where ASSIST stalls: how far guidance moves the prior toward u", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> int:
    from assistron.assembly.system import load_policy
    from assistron.util.machine import cpu_name

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default=None, help="policy spec (default: the shipped embedded)")
    p.add_argument("--draws", type=int, default=32)
    p.add_argument("--states", type=int, default=8)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/prior_confidence.json")
    p.add_argument("--plot", type=Path, nargs="+", help="plot finished result files, run nothing")
    args = p.parse_args(argv)
    if args.plot:
        plot(args.plot, ROOT / "benchmarks/results/prior_confidence.png")
        return 0
    torch.set_num_threads(1)
    t0 = time.time()
    states = collect_states(args.policy, args.states)
    policy = load_policy(args.policy)
    rows = [analyse(policy, s, args.draws) for s in states]
    summary = {
        "states": len(rows),
        "spread_normalized_median": float(np.median([r["spread_normalized"] for r in rows]))
        if rows
        else None,
        "sigma_u_default_normalized": rows[0]["pull"]["identity 0.005"]["sigma_u_normalized"]
        if rows
        else None,
        "fraction_closed_median": {
            k: float(np.median([r["pull"][k]["fraction_closed"] for r in rows]))
            for k in (rows[0]["pull"] if rows else {})
        },
    }
    result = {
        "case": "user00 (seed-100 population), scene 100, drawer then grape, Assistron",
        "policy": args.policy or "embedded (shipped)",
        "draws": args.draws,
        "summary": summary,
        "states": rows,
        "hardware": {"cpu": cpu_name(), "load_average_1min": os.getloadavg()[0]},
        "wall_s": time.time() - t0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
