"""The start-state probe with users (issue 27, item 1): from frozen states, people resume.

From each of ``--states`` frozen start states (the shipped data set of
``assistron.experiments.start_states``: where the calibration population left the arm, 24 per
sub-task, half with the object in the fingers; a seeded choice of the same number per sub-task,
half of them holding), the state's own simulated person works on the state's sub-task for
``--time`` seconds under each condition: Direct, and Assistron with one fusion / prior /
hold variant each. Paired on the states: exact McNemar (statsmodels) of each condition against
Direct and against the shipped default. Minutes a condition, not the hour of a full scene.

    .venv/bin/python benchmarks/start_state_users.py run --conditions direct,default,sigma_5e-3
    .venv/bin/python benchmarks/start_state_users.py table
    .venv/bin/python benchmarks/start_state_users.py list

Each condition's episodes are recorded as they finish under
``benchmarks/results/start_state_users/<condition>/`` (``--record`` of the sweeps: commit it,
a rerun resumes); the table goes to ``benchmarks/results/start_state_users.json``. A state is
left out of every condition when the person found nothing to do there (the episode ended in its
first second under every condition: the object already off the table, or the sub-task held).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "benchmarks/results/start_state_users"
RESULT = ROOT / "benchmarks/results/start_state_users.json"

CONDITIONS: dict[str, tuple[str, str | None, dict]] = {
    # name: (method, policy spec (None: the shipped default), EpisodeSpec variant)
    "direct": ("direct", None, {}),
    "default": ("assistron", None, {}),
    "sigma_5e-4": ("assistron", None, {"sigma_u_var": 5e-4}),
    "sigma_5e-3": ("assistron", None, {"sigma_u_var": 5e-3}),
    "vjp": ("assistron", None, {"blend_params": {"jacobian": "vjp"}}),
    "until_agree": ("assistron", None, {"assist_hold_rule": "until_agree"}),
    "contact_hold": ("assistron", None, {"assist_hold_rule": "contact"}),
    "hysteresis_0.3": ("assistron", None, {"tau_it_release": 0.3}),
    "backoff": ("assistron", None, {"assist_hold_rule": "backoff"}),
    "intent_handover_2s": ("assistron", None, {"intent_handover_s": 2.0}),
    "vla": ("vla", None, {}),
    # rung (c): the learned privileged-state prior (an upper bound on a learned prior, not a VLA)
    "rung_c": ("assistron", "state:", {}),
    "rung_c_vla": ("vla", "state:", {}),
    # rung (c'): the state prior after DAgger rounds on training scenes 5000-5999
    # (benchmarks/dagger.py round N ... --out outputs/dagger/rN; not shipped)
    "rung_c_dagger_r1": ("assistron", "state:outputs/dagger/r1/prior.pt", {}),
    "rung_c_dagger_r1_vla": ("vla", "state:outputs/dagger/r1/prior.pt", {}),
    "rung_c_dagger_r2": ("assistron", "state:outputs/dagger/r2/prior.pt", {}),
    "rung_c_dagger_r2_vla": ("vla", "state:outputs/dagger/r2/prior.pt", {}),
    # rung (b): the vision stand-in v3; (b'): v3 after DAgger rounds (benchmarks/dagger.py
    # vision-round N ... --out outputs/dagger_vision/rN; not shipped)
    "rung_b": ("assistron", "embedded:src/assistron/policies/checkpoints/embedded_v3.pt", {}),
    "rung_b_vla": ("vla", "embedded:src/assistron/policies/checkpoints/embedded_v3.pt", {}),
    "rung_b_dagger_r1": ("assistron", "embedded:outputs/dagger_vision/r1/prior.pt", {}),
    "rung_b_dagger_r1_vla": ("vla", "embedded:outputs/dagger_vision/r1/prior.pt", {}),
    "rung_d": ("assistron", "paper_regime", {}),
    "rung_d_spread_0.3": ("assistron", "paper_regime:contact_spread=0.3", {}),
    "rung_d_intent_2s": ("assistron", "paper_regime", {"intent_handover_s": 2.0}),
    "rung_d_sigma_5e-3": ("assistron", "paper_regime", {"sigma_u_var": 5e-3}),
    "rung_d_vjp": ("assistron", "paper_regime", {"blend_params": {"jacobian": "vjp"}}),
    # rung (d) without its contact errors: a prior that reaches like the expert from anywhere
    # and grasps and releases where the expert does (it still never turns a long object
    # upright for the cups): is the switching the prior's failure or the arbitration's?
    "rung_d_no_error": ("assistron", "paper_regime:grasp_error=0,release_error=0", {}),
    "rung_d_no_error_vla": ("vla", "paper_regime:grasp_error=0,release_error=0", {}),
    "rung_d_no_error_intent_2s": (
        "assistron",
        "paper_regime:grasp_error=0,release_error=0",
        {"intent_handover_s": 2.0},
    ),
}


def chosen_states(n: int, seed: int = 27) -> list[str]:
    """``n`` keys of the shipped data set: the same number per sub-task, half holding."""
    import numpy as np

    from assistron.experiments.start_states import load_dataset

    states = load_dataset()
    subtasks = sorted({s.subtask for s in states})
    per, rng, keys = max(1, n // len(subtasks)), np.random.default_rng(seed), []
    for name in subtasks:
        for holding in (True, False):
            pool = sorted(s.key for s in states if s.subtask == name and s.holding == holding)
            k = per // 2 + (per % 2 if holding else 0)
            keys += [pool[i] for i in sorted(rng.choice(len(pool), size=k, replace=False))]
    return keys


def run(args: argparse.Namespace) -> int:
    from assistron.assembly.system import Models
    from assistron.experiments.start_states import user_probe_specs
    from assistron.experiments.sweep import run_sweep

    keys = chosen_states(args.states)
    for name in _names(args.conditions):
        method, policy, variant = CONDITIONS[name]
        specs = user_probe_specs([method], keys, args.time, **variant)
        t0 = time.time()
        print(f"== {name}: {len(specs)} episodes", flush=True)
        run_sweep(
            specs,
            Models.resolve(policy),
            Path(args.out) / name,
            workers=args.workers,
            lockstep=args.lockstep,
            record=RECORDS / name,
        )
        print(f"== {name}: {time.time() - t0:.0f} s wall, load {os.getloadavg()}", flush=True)
    return table(args)


def _names(text: str) -> list[str]:
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in CONDITIONS]
    if bad:
        raise SystemExit(f"unknown condition(s) {bad}; known: {', '.join(CONDITIONS)}")
    return names


def _load(name: str) -> dict[str, dict]:
    """The condition's results by start state (from its record)."""
    from assistron.experiments import records

    folder = RECORDS / name
    out = {}
    for key in sorted(records.recorded(folder)):
        r = records.read(records.record_path(folder, key))
        out[r["protocol"]["start_state"]] = r
    return out


def _ok(r: dict) -> bool:
    return all(r["success"].values())


def _nothing_to_do(r: dict) -> bool:
    return len(r["timeline"]["t"]) <= 15 and not _ok(r)


def _row(name: str, runs: dict[str, dict], keys: list[str], refs: dict) -> dict:
    from assistron.experiments import attribution
    from assistron.experiments.stats import mcnemar_exact

    ok = [_ok(runs[k]) for k in keys]
    (why,) = attribution.summarize([runs[k] for k in keys]).values()
    row = {
        "states": len(keys),
        "success": sum(ok) / len(keys),
        "per_subtask": {},
        "active_input": sum(runs[k]["joystick_share"] for k in keys) / len(keys),
        "switches_per_min": why["switches_per_min"],  # as the scene-recovery tables count them
        "failure_causes": why["causes_total"],
        "mode_share": why["mode_share"],
        "protocol": runs[keys[0]]["protocol"],
    }
    for sub in sorted({runs[k]["subtasks"][0] for k in keys}):
        mine = [_ok(runs[k]) for k in keys if runs[k]["subtasks"][0] == sub]
        row["per_subtask"][sub] = sum(mine) / len(mine)
    for ref, ref_runs in refs.items():
        if ref != name and all(k in ref_runs for k in keys):
            row[f"vs_{ref}"] = mcnemar_exact(ok, [_ok(ref_runs[k]) for k in keys])
    return row


def table(args: argparse.Namespace) -> int:
    from assistron.experiments.start_states import frozen_state
    from assistron.experiments.stats import mcnemar_exact
    from assistron.util.files import atomic_write_bytes
    from assistron.util.machine import cpu_name

    runs = {n: _load(n) for n in CONDITIONS if (RECORDS / n).is_dir()}
    runs = {n: r for n, r in runs.items() if r}
    if "direct" not in runs:
        raise SystemExit("no Direct results recorded yet: run --conditions direct first")
    full = set(runs["direct"])
    for name in [n for n, r in runs.items() if not full <= set(r)]:
        print(f"{name}: {len(set(runs[name]) & full)} of {len(full)} states so far, left out")
        del runs[name]
    keys = sorted(full)
    empty = [k for k in keys if all(_nothing_to_do(r[k]) for r in runs.values())]
    keys = [k for k in keys if k not in empty]
    refs = {n: runs[n] for n in ("direct", "default", "rung_b", "rung_c") if n in runs}
    rows = {n: _row(n, r, keys, refs) for n, r in runs.items()}
    for name, row in rows.items():  # shared against the same prior alone, where both ran
        alone = runs.get(f"{name}_vla") or (runs.get("vla") if name == "default" else None)
        if alone is not None:
            shared = [_ok(runs[name][k]) for k in keys]
            row["vs_prior_alone"] = mcnemar_exact(shared, [_ok(alone[k]) for k in keys])
    _print(rows)
    out = {
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "load": os.getloadavg()},
        "protocol": {
            "time_s": runs["direct"][keys[0]]["protocol"]["time_limit_s"],
            "states": keys,
            "left_out_nothing_to_do": empty,
            "phases": dict(Counter(frozen_state(k).phase for k in keys)),
        },
        "conditions": rows,
    }
    atomic_write_bytes(RESULT, (json.dumps(out, indent=1) + "\n").encode())
    print(f"wrote {RESULT.relative_to(ROOT)}")
    return 0


def _print(rows: dict[str, dict]) -> None:
    subs = sorted({s for r in rows.values() for s in r["per_subtask"]})
    head = "| condition | states | success | " + " | ".join(subs)
    print(
        head + " | active input | switches/min | failures: flapping / never reached / other |"
        " vs Direct (only it / only Direct, p) |"
    )
    print("|---" * (len(subs) + 7) + "|")
    for name, r in rows.items():
        vs = r.get("vs_direct")
        cmp = "-" if vs is None else f"{vs['only_a']} / {vs['only_b']}, p = {vs['p']:.3g}"
        per = " | ".join(f"{100 * r['per_subtask'].get(s, 0):.0f}%" for s in subs)
        c = r["failure_causes"]
        other = sum(c.values()) - c["flapping"] - c["never reached"]
        print(
            f"| {name} | {r['states']} | {100 * r['success']:.1f}% | {per} | "
            f"{100 * r['active_input']:.0f}% | {r['switches_per_min']:.1f} | "
            f"{c['flapping']} / {c['never reached']} / {other} | {cmp} |"
        )


def list_states(args: argparse.Namespace) -> int:
    from assistron.experiments.start_states import load_dataset

    chosen = set(chosen_states(args.states))
    for s in load_dataset():
        mark = "*" if s.key in chosen else " "
        print(f"{mark} {s.key}  {s.subtask:24s} {s.phase:10s} holding={s.holding}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run conditions (each resumes from its record)")
    r.add_argument("--conditions", default="direct,default", help=", ".join(CONDITIONS))
    r.add_argument("--time", type=float, default=60.0, help="seconds from each state")
    r.add_argument("--out", default=str(ROOT / "outputs/start_state_users"))
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--lockstep", type=int, default=10)
    for q in (r, sub.add_parser("list", help="the frozen states, * = chosen")):
        q.add_argument("--states", type=int, default=40, help="states, the same per sub-task")
    sub.add_parser("table", help="the table from the records")
    args = p.parse_args(argv)
    return {"run": run, "table": table, "list": list_states}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
