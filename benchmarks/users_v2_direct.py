"""Direct with the old and the new simulated users, side by side (issue 27, item 3).

The users changed in two steps: the bug fixes that show only when someone else moves the arm
(way-points of the task, retreats that end when the hand is clear, a 30 s phase timeout,
re-checking finished sub-tasks, one "open enough" for the drawer), then the behaviour rules
R1-R3 frozen in ``docs/calibration.md`` before any run with them. Each version ran the
calibration population on **Direct only** (17 users, seed 100, all five sub-tasks, 420 s cut,
2 workers) from a snapshot of ``src/`` at its commit:

    PYTHONPATH=<snapshot>/src assistron experiment scene-recovery --methods direct \\
        --users 17 --seed 100 --time-limit 420 --out DIR --workers 2

    .venv/bin/python benchmarks/users_v2_direct.py \\
        old=DIR@COMMIT fixes=DIR@COMMIT new=DIR@COMMIT [--load LABEL="uptime line" ...]

writes ``benchmarks/results/users_v2_direct.json``: per version the calibration summary
(``calibrate_users.summarize``: partial success, median / mean time, unfinished, per
sub-task) and each user's partial success and time; per later version the users that gained or
lost sub-tasks against the first. Nothing here runs or reads VLA or Assistron episodes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from calibrate_users import TARGET, summarize  # noqa: E402


def per_user(out: Path) -> dict[str, dict]:
    """Each Direct episode of the sweep in ``out``: the user's score, time and sub-tasks."""
    from assistron.experiments.harness import load_results

    rows = {}
    for r in load_results(out):
        if r["method"] == "direct":
            rows[r["user"]] = {
                "seed": r["seed"],
                "partial_success": r["partial_success"],
                "completion_time_s": round(float(r["completion_time"]), 2),
                "success": r["success"],
            }
    return dict(sorted(rows.items()))


def paired(base: dict[str, dict], other: dict[str, dict]) -> dict:
    """Users of ``other`` against the same users of ``base``: gained, lost, same sub-tasks."""
    common = sorted(set(base) & set(other))
    delta = {u: other[u]["partial_success"] - base[u]["partial_success"] for u in common}
    return {
        "users": len(common),
        "gained": {u: round(d * 5) for u, d in delta.items() if d > 1e-9},
        "lost": {u: round(-d * 5) for u, d in delta.items() if d < -1e-9},
        "same": sum(abs(d) <= 1e-9 for d in delta.values()),
        "subtasks_changed": {
            u: sorted(k for k, v in other[u]["success"].items() if v != base[u]["success"].get(k))
            for u in common
            if other[u]["success"] != base[u]["success"]
        },
    }


def build(pairs: list[str], loads: dict[str, str]) -> dict:
    from assistron.util.machine import cpu_name

    versions: dict[str, dict] = {}
    users: dict[str, dict] = {}
    for pair in pairs:
        label, _, rest = pair.partition("=")
        path, _, commit = rest.partition("@")
        users[label] = per_user(Path(path))
        versions[label] = {
            "commit": commit or None,
            "machine_load": loads.get(label),
            **summarize(Path(path)),
            "per_user": users[label],
        }
    first = next(iter(users))
    return {
        "protocol": "Direct only, 17 users, population seed 100, all five sub-tasks, 420 s cut",
        "targets": TARGET,
        "versions": versions,
        f"against_{first}": {k: paired(users[first], v) for k, v in users.items() if k != first},
        "hardware": {"cpu": cpu_name(), "logical_cpus": os.cpu_count()},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", help="LABEL=DIR@COMMIT of finished Direct sweeps")
    ap.add_argument("--load", action="append", default=[], help='LABEL="load during the run"')
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks/results/users_v2_direct.json")
    args = ap.parse_args(argv)
    loads = dict(item.partition("=")[::2] for item in args.load)
    result = build(args.pairs, loads)
    for label, v in result["versions"].items():
        median, mean = v["median_completion_time_s"], v["mean_completion_time_s"]
        print(
            f"{label:8s} partial {v['partial_success']:.3f}  median {median:.1f} s  "
            f"mean {mean:.1f} s  unfinished {v['unfinished']}  "
            + " / ".join(f"{x:.0%}" for x in v["subtask_success"].values())
        )
    atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
