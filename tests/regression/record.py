"""Re-record the behaviour fixture with the current code:

    .venv/bin/python tests/regression/record.py tests/regression/fixture_vN.json

writes ``fixture_vN.json`` (each case's per-tick decisions) and ``fixture_vN.npz`` (the env's
snapshot before every tick, for the teacher-forced replay), then checks the new fixture the way
another CPU would read it: each case is replayed teacher-forced in child processes whose torch
kernels take other code paths (2 threads; ATen's portable kernels; oneDNN limited to SSE4.1;
all three at once: the paths by which CPUs differ) and must give the same decisions with
continuous outputs within a tenth of the test's tolerance. A fixture that fails this check is
not written (a decision sat on a threshold: record another seed or say why). The measured
deviations go into the fixture.

Record a new version N (the current one plus 1) only for a deliberate behaviour change, in its
own commit, saying what changed and by how much. Run without an argument (or ``--help``) it
prints the name of the next version.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).parents[1]))  # tests/: test_regression's package

from cpu import this_cpu
from replay import (
    CASES,
    KIND,
    SEED,
    TOLERANCE,
    USER,
    VARIANTS,
    Trace,
    case_name,
    first_difference,
    load,
    max_deviation,
    npz_path,
    replay,
    snapshots,
)

from assistron.util.files import atomic_write_bytes, write_npz

HERE = Path(__file__).parent


def _case_dict(method, blending, ticks, subtasks, prompt) -> dict:
    return {
        "method": method,
        "blending": blending,
        "ticks": ticks,
        "subtasks": list(subtasks),
        "prompt": prompt,
    }


def _arrays(name: str, trace: Trace) -> dict[str, np.ndarray]:
    snaps = trace.snapshots
    return {
        f"{name}/state": np.stack([s.state for s in snaps]),
        f"{name}/steps": np.array([s.steps for s in snaps], np.int64),
        f"{name}/gripper_closed": np.array([s.gripper_closed for s in snaps], bool),
    }


def verify(json_path: Path, variant: str) -> dict[str, dict]:
    """Teacher-forced replay of every case in this process (its kernels as the environment
    set them): per case the first difference (None) and the largest deviations."""
    meta, arrays = load(json_path)
    only = os.environ.get("REGRESSION_CASES")
    out = {}
    for case in meta["cases"]:
        name = case_name(case)
        if only and name not in only.split(","):
            continue
        trace = replay(case, forced=snapshots(arrays, name))
        out[name] = {
            "difference": first_difference(trace.rows, case["rows"], TOLERANCE),
            **max_deviation(trace.rows, case["rows"]),
        }
        print(variant, name, out[name], file=sys.stderr)
    return out


def check_variants(json_path: Path) -> dict[str, dict]:
    """:func:`verify` in one child process per :data:`VARIANTS` entry; raises when a decision
    differs or a deviation exceeds a tenth of the tolerance."""
    measured = {}
    for variant, env in VARIANTS.items():
        cmd = [sys.executable, __file__, "--verify", str(json_path), variant]
        done = subprocess.run(
            cmd, env=os.environ | env, capture_output=True, text=True, check=False
        )
        if done.returncode != 0:
            raise RuntimeError(f"{variant}: the check failed:\n{done.stderr[-3000:]}")
        measured[variant] = json.loads(done.stdout)
        for name, dev in measured[variant].items():
            too_far = dev["executed"] > TOLERANCE.executed / 10 or dev["p_it"] > TOLERANCE.p_it / 10
            if dev["difference"] is not None or too_far:
                raise RuntimeError(f"{variant}, {name}: not robust to other kernels: {dev}")
    return measured


def main(out: Path) -> None:
    import mujoco
    import torch

    cases, arrays = [], {}
    for spec in CASES:
        case = _case_dict(*spec)
        trace = replay(case)
        cases.append(case | {"rows": trace.rows, "success": trace.success, "qpos": trace.qpos})
        arrays |= _arrays(case_name(case), trace)
        print(case_name(case), len(trace.rows), trace.success, file=sys.stderr)
    meta = {
        "user": USER,
        "seed": SEED,
        "cpu": this_cpu(),
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "cases": cases,
    }
    tmp = out.with_name(out.stem + ".unchecked.json")
    write_npz(npz_path(tmp), KIND, 1, arrays, compressed=True)
    atomic_write_bytes(tmp, json.dumps(meta).encode())
    try:
        meta["verified"] = check_variants(tmp)
    finally:
        tmp.unlink()
    os.replace(npz_path(tmp), npz_path(out))
    atomic_write_bytes(out, json.dumps(meta).encode())


def usage() -> str:
    """How to call this script, naming the next fixture version."""
    from regression.test_regression import VERSION

    rel = HERE.relative_to(Path.cwd()) if HERE.is_relative_to(Path.cwd()) else HERE
    return (
        f"usage: {rel / 'record.py'} OUT.json\n"
        f"  a deliberate behaviour change: {rel / f'fixture_v{VERSION + 1}.json'} "
        f"(the current version is v{VERSION})"
    )


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--verify":
        print(json.dumps(verify(Path(sys.argv[2]), sys.argv[3])))
        sys.exit(0)
    if len(sys.argv) != 2 or sys.argv[1] in ("-h", "--help"):
        print(usage(), file=sys.stderr)
        sys.exit(2)
    main(Path(sys.argv[1]))
