"""Re-record the behaviour fixture with the current code, on this CPU:

    .venv/bin/python tests/regression/record.py tests/regression/fixture_vN.json

For a deliberate behaviour change: a new version N (the current one plus 1), in its own commit,
saying what changed and by how much (the fixtures of the previous version on other CPUs go; the
test then checks only the CPU-independent cases there until someone records on such a CPU). For
another CPU vendor of the current version: ``fixture_vN_<vendor>.json`` (``cpu.py`` says why).
Run without an argument, it prints both names with the current version (``VERSION`` of
``test_regression.py``, the newest fixture).
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).parents[1]))  # tests/: test_regression's package

from cpu import this_cpu
from replay import CASES, SEED, USER, replay

HERE = Path(__file__).parent


def main(out: Path) -> None:
    cases = []
    for method, blending, ticks, subtasks, prompt in CASES:
        case = {
            "method": method,
            "blending": blending,
            "ticks": ticks,
            "subtasks": list(subtasks),
            "prompt": prompt,
        }
        rows, success, qpos = replay(case)
        cases.append(case | {"rows": rows, "success": success, "qpos": qpos})
        print(method, blending, len(rows), success, file=sys.stderr)
    out.write_text(json.dumps({"user": USER, "seed": SEED, "cpu": this_cpu(), "cases": cases}))


def usage() -> str:
    """How to call this script, naming the fixtures of the current behaviour version."""
    from regression.test_regression import VERSION

    rel = HERE.relative_to(Path.cwd()) if HERE.is_relative_to(Path.cwd()) else HERE
    return (
        f"usage: {rel / 'record.py'} OUT.json\n"
        f"  a deliberate behaviour change: {rel / f'fixture_v{VERSION + 1}.json'}\n"
        f"  the current version (v{VERSION}) on another CPU vendor: "
        f"{rel / f'fixture_v{VERSION}_<vendor>.json'}"
    )


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] in ("-h", "--help"):
        print(usage(), file=sys.stderr)
        sys.exit(2)
    main(Path(sys.argv[1]))
