"""Why control changes hands: the switch anatomy of finished sweeps, side by side.

Reads the episode results of one or more ``assistron experiment`` output folders (each
``LABEL=FOLDER``), pools each folder's episodes per method (:mod:`assistron.experiments.switches`)
and prints a table: partial success, switches / takeovers / retakes a minute, the share of quick
retakes, how long AUTO ran before a retake. Writes ``benchmarks/results/<name>.json``.

    python benchmarks/switch_anatomy.py --name flap_fix before=OUT_A after=OUT_B
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from assistron.experiments.switches import summarize
from assistron.util.files import atomic_write_bytes
from assistron.util.machine import cpu_name

RESULTS = Path(__file__).parent / "results"


def episodes(folder: Path) -> list[dict]:
    """Every episode result under ``folder/episodes`` (the sweep's layout)."""
    return [json.loads(p.read_text()) for p in sorted((folder / "episodes").glob("*.json"))]


def compact(r: dict) -> dict:
    """An episode's outcome without its per-tick timeline (kilobytes, not megabytes)."""
    keep = ("key", "user", "seed", "success", "partial_success", "completion_time")
    keep += ("joystick_share", "voice_share", "mode_share", "termination_reason")
    one = {k: r.get(k) for k in keep}
    one["switches_per_min"] = summarize([r]).get(r["method"], {}).get("switches_per_min")
    return one


def row(results: list[dict]) -> dict:
    """One folder's numbers: per method, partial success and the pooled switch anatomy."""
    out = {}
    for method, anat in summarize(results).items():
        mine = [r for r in results if r["method"] == method]
        ps = [r["partial_success"] for r in mine]
        subtasks = sorted({k for r in mine for k in r["success"]})
        out[method] = {
            "episodes": len(mine),
            "partial_success_mean": sum(ps) / len(ps),
            "per_subtask": {
                s: sum(r["success"].get(s, False) for r in mine) / len(mine) for s in subtasks
            },
            "protocol": mine[0].get("protocol"),
            **anat,
            "episodes_compact": [compact(r) for r in mine],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", metavar="LABEL=FOLDER")
    ap.add_argument("--name", required=True, help="results/<name>.json")
    args = ap.parse_args()
    table = {}
    for item in args.folders:
        label, _, folder = item.partition("=")
        if not folder:
            ap.error(f"write each folder as LABEL=FOLDER; got {item!r}")
        table[label] = row(episodes(Path(folder)))
    cols = ("partial_success_mean", "switches_per_min", "takeovers_per_min", "retakes_per_min")
    print(f"{'label':<28}{'method':<12}" + "".join(f"{c[:18]:>20}" for c in cols) + f"{'quick':>8}")
    for label, methods in table.items():
        for method, r in methods.items():
            vals = "".join(f"{r[c]:>20.3f}" for c in cols)
            print(f"{label:<28}{method:<12}{vals}{r['quick_retake_share']!s:>8}")
    doc = {
        "machine": {"cpu": cpu_name(), "load_average": os.getloadavg()},
        "folders": dict(item.partition("=")[::2] for item in args.folders),
        "table": table,
    }
    RESULTS.mkdir(exist_ok=True)
    atomic_write_bytes(RESULTS / f"{args.name}.json", json.dumps(doc, indent=1).encode())


if __name__ == "__main__":
    main()
