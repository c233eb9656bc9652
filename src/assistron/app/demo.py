"""``assistron demo``: the project's main job, runnable on a fresh machine with ``make demo``.

1. A small scene-recovery comparison (paper Sec. 5.1) in simulation: three simulated users
   (expert, novice, impaired) each work the MuJoCo table with the Direct joystick, the VLA
   alone (voice only) and Assistron, on all five sub-tasks with the paper's 7-minute cut, with
   the embedded default policy and interaction detector shipped in the package; the episodes
   run in lockstep (two groups, one per worker: :mod:`assistron.experiments.lockstep`).
   Report: markdown + JSON + figures.
2. The guidance demo: on a bimodal action prior (two ways to do the task) with a user command
   near one mode, posterior guidance against the exact posterior and the baselines.

``assistron experiment scene-recovery`` runs the full version (17 users). The paper's numbers
are printed only beside a run of the paper's protocol (all five sub-tasks, the 7-minute cut):
a shorter demo (``--subtasks``, ``--time-limit``) has its table stand alone, with a line saying
what it shows.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from assistron.errors import ConfigError
from assistron.policies.registry import policy_help

DEFAULT_OUT = Path("outputs/demo")
DEMO_SUBTASKS = (
    "open_drawer",
    "grape_in_drawer",
    "avocado_in_box",
    "marker_in_red_cup",
    "toothpaste_in_blue_cup",
)
"""The whole scene (the paper's five sub-tasks, in order)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` command."""
    p = sub.add_parser("demo", help="run the main demo (short scene recovery + guidance)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    p.add_argument("--samples", type=int, default=3000, help="guidance demo: samples/method")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--users", default="expert,novice,impaired", help="profiles, one user each")
    p.add_argument("--subtasks", default=",".join(DEMO_SUBTASKS))
    p.add_argument(
        "--time-limit", type=float, default=420.0, help="seconds per episode (paper: 420)"
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--lockstep",
        type=int,
        default=5,
        metavar="N",
        help="episodes a worker steps together (default 5: the 9 episodes in two groups)",
    )
    p.add_argument("--policy", default=None, help=policy_help())
    p.add_argument("--detector", type=Path, default=None, help="interaction-detector weights")
    p.add_argument("--skip-scene", action="store_true", help="only the guidance demo")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.samples < 100:
        raise ConfigError("--samples must be at least 100 for the shares to mean anything")
    if not args.skip_scene:
        scene_recovery_demo(args)
    report = guidance_demo(args.out, num_samples=args.samples, seed=args.seed)
    print(report["markdown"])
    print(
        f"wrote {report['figure']}, {args.out / 'guidance_demo.md'}, "
        f"{args.out / 'guidance_demo.json'}"
    )
    return 0


def scene_recovery_demo(args: argparse.Namespace) -> dict:
    """The short scene-recovery comparison; methods without shipped models are skipped, loudly."""
    from dataclasses import replace

    from assistron.assembly.system import Models
    from assistron.experiments import scene_recovery
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep
    from assistron.sim.subtasks import check_names
    from assistron.users.profiles import profile

    subtasks = check_names(x for x in args.subtasks.split(",") if x)
    users = [replace(profile(n.strip()), name=f"{n.strip()}") for n in args.users.split(",")]
    models = Models.resolve(args.policy, args.detector)
    methods = ["direct", "vla", "assistron"]
    out = Path(args.out) / "scene_recovery"
    specs = specs_for(methods, users, args.seed, subtasks, time_limit_s=args.time_limit)
    lockstep = int(getattr(args, "lockstep", 5))
    if lockstep < 1:
        raise ConfigError("--lockstep must be >= 1 (1: every episode alone)")
    results = run_sweep(specs, models, out, workers=args.workers, lockstep=lockstep)
    paper = scene_recovery.is_paper_protocol(subtasks, args.time_limit)
    rep = scene_recovery.report(
        results,
        out,
        title=f"Scene recovery demo: {len(users)} simulated users, "
        f"sub-tasks {', '.join(subtasks)}, {args.time_limit:.0f} s cut",
        paper=paper,
        note=None if paper else demo_note(len(users), subtasks, args.time_limit),
    )
    print(rep["markdown"])
    print(
        f"wrote {out}/scene_recovery.md, scene_recovery.json, "
        + ", ".join(Path(f).name for f in rep["figures"].values())
    )
    return rep


def demo_note(users: int, subtasks: tuple[str, ...], time_limit_s: float) -> str:
    """What a short demo run shows, and why the paper's numbers are not beside it."""
    return (
        f"What this shows: the whole pipeline end to end (simulated users, the joystick, voice, "
        f"the shipped vision stand-in and interaction detector, arbitration and posterior "
        f"guidance) on {users} users, {', '.join(subtasks)} only, {time_limit_s:.0f} s per "
        "episode. It is not the paper's protocol (17 participants, all five sub-tasks, a "
        "7-minute cut), so the paper's numbers are not printed beside it: a drawer-only "
        "success rate does not compare with the paper's whole-scene partial success. The "
        "full protocol is `assistron experiment scene-recovery`; its measured results are in "
        "benchmarks/results/experiments.json and the README."
    )


def guidance_demo(out_dir: Path, num_samples: int = 3000, seed: int = 0) -> dict:
    """Run every method on the bimodal prior; write ``guidance_bimodal.png`` + report."""
    import torch

    from assistron.core.flow import sample
    from assistron.core.priors import bimodal_prior
    from assistron.experiments.fidelity import (
        FIDELITY_METHODS,
        MethodConfig,
        fidelity,
        mode_shares,
        run_methods,
    )

    torch.manual_seed(seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    component_std, sigma_u = 0.35, 0.5
    prior = bimodal_prior(separation=2.0, std=component_std)
    u = torch.tensor([1.6, 0.3], dtype=torch.float64)
    gen = torch.Generator().manual_seed(seed)
    noise = torch.randn(num_samples, 2, dtype=torch.float64, generator=gen)
    post = prior.posterior(u, sigma_u)
    panels = {
        "VLA prior (unguided)": sample(prior.velocity, noise, 10),
        "exact posterior p(a|u)": post.sample(num_samples, generator=gen),
    }
    names = {
        "identity": "posterior guidance (paper, J=I)",
        "vjp": "posterior guidance (exact VJP)",
        "linear": "linear blending (alpha=0.5)",
        "diffusion": "diffusion assistance (gamma=0.5)",
    }
    config = MethodConfig(prior_std=component_std, linear_alpha=0.5)
    runs = run_methods(prior, u, sigma_u, noise, config)
    panels.update({names.get(k) or FIDELITY_METHODS.describe(k) or k: v for k, v in runs.items()})

    rows = []
    for title, x in panels.items():
        row = {"method": title, **mode_shares(x), **fidelity(x, post)}
        rows.append(row)

    figure = _guidance_figure(panels, rows, u, sigma_u, out_dir / "guidance_bimodal.png")

    lines = [
        "# Guidance demo: bimodal prior",
        "",
        f"{num_samples} samples per method, 10 Euler steps, Sigma_u = {sigma_u}, "
        f"u = ({u[0]:.1f}, {u[1]:.1f}), seed {seed}.",
        "",
        "| method | in user's mode | between modes | mean error / post. std | std ratio |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['right_mode']:.1%} | {r['between']:.1%} | "
            f"{r['mean_err_over_std']:.2f} | {r['std_ratio']:.2f} |"
        )
    markdown = "\n".join(lines) + "\n"
    (out_dir / "guidance_demo.md").write_text(markdown)
    (out_dir / "guidance_demo.json").write_text(json.dumps({"rows": rows}, indent=2))
    return {"figure": figure, "rows": rows, "markdown": markdown}


def _guidance_figure(panels: dict, rows: list[dict], u: Any, sigma_u: float, figure: Path) -> Path:
    """The samples of each method (one panel each) around the user's command, to ``figure``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 3
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(13, 4 * nrows), sharex=True, sharey=True)
    for ax in axes.flat[len(panels) :]:
        ax.set_axis_off()
    for ax, (title, x), row in zip(axes.flat, panels.items(), rows, strict=False):
        ax.scatter(x[:, 0], x[:, 1], s=3, alpha=0.35, color="tab:blue", rasterized=True)
        ax.scatter([u[0]], [u[1]], marker="*", s=250, color="tab:red", label="user command u")
        ax.axvspan(-1, 1, color="0.9", zorder=-1)
        ax.set_title(
            f"{title}\nin user's mode {row['right_mode']:.0%}, between modes {row['between']:.0%}",
            fontsize=10,
        )
        ax.set_xlim(-3.5, 3.5)
        ax.set_ylim(-2.5, 2.5)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="lower left", fontsize=8)
    fig.suptitle(
        "Bimodal action prior (modes at a0 = -2 and +2), user command near the right mode, "
        f"Sigma_u = {sigma_u}\nshaded: between the modes (what neither mode would do)",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    return figure
