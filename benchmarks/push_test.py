"""Push test (issue 27, item 1): where does the hand settle when a person pushes against the
rung (d) control prior at its wrong contact point, for each fusion setting?

From frozen start states (the package's start-state data set) the control prior
(``--policy paper_regime``, grasp 3 cm too high, release 10 cm short) drives alone to its
contact point; then a person holds a constant hand speed toward the right point for 8 s while
the loop fuses it in (``assistron.experiments.probes.push_from``). Grid: Sigma_u x the prior's
spread at contact (``contact_spread``) x the blend (identity guidance, the paper's; VJP with
the prior's std at contact). Each run is appended to ``benchmarks/results/push_test/runs.jsonl``
as it finishes (a re-run resumes); the summary (median kappa per setting beside the closed
form of ``probes.settle_kappa``, share of pushes that reached the right point) goes to
``benchmarks/results/push_test.json`` and a figure.

    .venv/bin/python benchmarks/push_test.py [--states 6] [--speed 0.05] [--summary-only]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from itertools import product
from pathlib import Path

import numpy as np

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
RUNS = OUT / "push_test" / "runs.jsonl"
SIGMAS = (1e-9, 5e-5, 5e-4, 5e-3)  # 1e-9: "0", full trust (LoopConfig needs > 0)
CONTACT_SPREADS = (None, 0.1, 0.3)
BLENDS = ("identity", "vjp")


def settings() -> list[dict]:
    return [
        {"sigma_u": s, "contact_spread": c, "blend": b}
        for s, c, b in product(SIGMAS, CONTACT_SPREADS, BLENDS)
    ]


def _spread(setting: dict) -> float:
    from assistron.policies.paper_regime import PaperRegimeConfig

    c = setting["contact_spread"]
    return PaperRegimeConfig().spread if c is None else c


def _fusion(setting: dict):
    from assistron.experiments.probes import Fusion
    from assistron.policies.paper_regime import JOINT_HALF_RANGE

    std = _spread(setting) / JOINT_HALF_RANGE
    vjp = setting["blend"] == "vjp"
    return Fusion(setting["sigma_u"], setting["blend"], std if vjp else None)


def _policy(setting: dict) -> str:
    c = setting["contact_spread"]
    return "paper_regime" if c is None else f"paper_regime:contact_spread={c}"


def pick_states(n: int) -> list:
    """``n`` grasp states (hand empty, reaching for an object or the handle) and ``n`` release
    states (an object in the fingers), in the data set's order."""
    from assistron.experiments.start_states import load_dataset

    states = load_dataset()
    grasp = [s for s in states if not s.holding and s.phase in ("descend", "approach")]
    release = [s for s in states if s.holding and s.subtask != "open_drawer"]
    return _round_robin(grasp, n) + _round_robin(release, n)


def _round_robin(states: list, n: int) -> list:
    """The first ``n`` of ``states`` taken one sub-task at a time (every sub-task in turn)."""
    by: dict[str, list] = {}
    for s in states:
        by.setdefault(s.subtask, []).append(s)
    out: list = []
    while len(out) < n and any(by.values()):
        for name in sorted(by):
            if by[name] and len(out) < n:
                out.append(by[name].pop(0))
    return out


def _key(state, setting: dict, speed: float) -> str:
    s = setting
    return f"{state.key}|{s['sigma_u']:g}|{s['contact_spread']}|{s['blend']}|{speed:g}"


def run(n_states: int, speed: float) -> None:
    from tqdm import tqdm

    from assistron.experiments.probes import push_from

    RUNS.parent.mkdir(parents=True, exist_ok=True)
    done = {json.loads(x)["run"] for x in RUNS.read_text().splitlines()} if RUNS.exists() else set()
    todo = [(st, s) for s in settings() for st in pick_states(n_states)]
    todo = [(st, s) for st, s in todo if _key(st, s, speed) not in done]
    for st, s in tqdm(todo, desc="pushes", unit="push"):
        res = push_from(st, _fusion(s), _policy(s), speed)
        row = {"run": _key(st, s, speed), **s, "speed": speed, "result": None}
        if res is not None:
            row["result"] = res.to_dict()
        with RUNS.open("a") as fh:  # one line per finished push: a re-run resumes
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


def summarize(speed: float) -> dict:
    from assistron.experiments.probes import fusion_gains, settle_kappa
    from assistron.policies.paper_regime import JOINT_HALF_RANGE, PaperRegimeConfig

    rows = [json.loads(x) for x in RUNS.read_text().splitlines()]
    rows = [r for r in rows if r["speed"] == speed]
    out = []
    for s in settings():
        mine = [r for r in rows if all(r[k] == v for k, v in s.items())]
        res = [r["result"] for r in mine if r["result"] is not None]
        ac, as_ = fusion_gains(
            _fusion(s), _spread(s) / JOINT_HALF_RANGE, PaperRegimeConfig().smoothness
        )
        entry = {**s, "pushes": len(mine), "with_contact": len(res)}
        entry["closed_form"] = {
            "alpha_c": round(ac, 3),
            "alpha_s": round(as_, 3),
            "kappa_s": round(settle_kappa(ac, as_), 3),
        }
        for kind in ("grasp", "release"):
            k = [r for r in res if r["kind"] == kind]
            entry[kind] = {
                "n": len(k),
                "reached": sum(r["reached"] for r in k),
                "kappa_s_median": float(np.median([r["kappa_s"] for r in k])) if k else None,
                "settle_s_median": float(np.median([r["settle_s"] for r in k])) if k else None,
            }
        out.append(entry)
    return {"speed_mps": speed, "settings": out}


def _table(doc: dict) -> str:
    head = f"{'Sigma_u':>8} {'contact':>7} {'blend':>8} | {'kappa cf':>8} | {'grasp k':>7} reached"
    lines = [head + f" | {'release k':>9} reached"]
    for e in doc["settings"]:
        g, r = e["grasp"], e["release"]

        def k(x):
            return "-" if x["kappa_s_median"] is None else f"{x['kappa_s_median']:.2f}"

        lines.append(
            f"{e['sigma_u']:>8g} {e['contact_spread']!s:>7} {e['blend']:>8} | "
            f"{e['closed_form']['kappa_s']:>8.2f} | {k(g):>7} {g['reached']:>3}/{g['n']:<3} | "
            f"{k(r):>9} {r['reached']:>3}/{r['n']:<3}"
        )
    return "\n".join(lines)


def _figure(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, blend in zip(axes, BLENDS, strict=True):
        for c in CONTACT_SPREADS:
            es = [e for e in doc["settings"] if e["blend"] == blend and e["contact_spread"] == c]
            xs = [max(e["sigma_u"], 1e-6) for e in es]
            ax.plot(
                xs,
                [e["closed_form"]["kappa_s"] for e in es],
                "--",
                label=f"closed form, contact {c}",
            )
            ys = [e["release"]["kappa_s_median"] for e in es]
            ax.plot(
                xs,
                [np.nan if y is None else y for y in ys],
                "o-",
                label=f"release pushes, contact {c}",
            )
        ax.axhline(0.10 / doc["speed_mps"], color="k", lw=0.8)
        ax.text(
            1.2e-6, 0.10 / doc["speed_mps"] * 1.05, "needed for the 10 cm release error", fontsize=8
        )
        ax.set_xscale("log")
        ax.set_ylim(0, 8)
        ax.set_title(f"{blend} guidance")
        ax.set_xlabel("Sigma_u (rad/s)^2 (1e-6: full trust)")
    axes[0].set_ylabel(
        f"kappa = rest point past the prior's / |u| (s), |u| = {doc['speed_mps']} m/s"
    )
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    from assistron.util.machine import cpu_name

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=6, help="grasp states and release states each")
    ap.add_argument("--speed", type=float, default=0.05, help="the person's hand speed, m/s")
    ap.add_argument("--summary-only", action="store_true")
    args = ap.parse_args(argv)
    load0, t0 = os.getloadavg(), time.monotonic()
    if not args.summary_only:
        run(args.states, args.speed)
    doc = {
        "what": __doc__.split("\n\n")[0],
        "hardware": {"cpu": cpu_name(), "load_average_at_start": load0},
        "wall_s": time.monotonic() - t0,
        **summarize(args.speed),
    }
    atomic_write_text((OUT / "push_test.json"), json.dumps(doc, indent=1) + "\n")
    _figure(doc, OUT / "push_test.png")
    print(_table(doc))
    print(f"wrote {OUT / 'push_test.json'} and push_test.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
