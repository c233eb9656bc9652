"""Re-record the behaviour fixture with the current code, on this CPU:

    .venv/bin/python tests/regression/record.py tests/regression/fixture_vN.json

For a deliberate behaviour change: a new version N, in its own commit, saying what changed and
by how much (the fixtures of the previous version on other CPUs go; the test then checks only
the CPU-independent cases there until someone records on such a CPU). For another CPU vendor
of the current version: ``fixture_vN_<vendor>.json`` (``cpu.py`` says why).
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from cpu import this_cpu
from replay import CASES, SEED, USER, replay


def main(out: Path) -> None:
    cases = []
    for method, blending, ticks, subtasks, prompt in CASES:
        case = {"method": method, "blending": blending, "ticks": ticks,
                "subtasks": list(subtasks), "prompt": prompt}  # fmt: skip
        rows, success, qpos = replay(case)
        cases.append(case | {"rows": rows, "success": success, "qpos": qpos})
        print(method, blending, len(rows), success, file=sys.stderr)
    out.write_text(json.dumps({"user": USER, "seed": SEED, "cpu": this_cpu(), "cases": cases}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
