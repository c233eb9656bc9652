"""Re-record the behaviour fixture with the current code (run only for a deliberate behaviour
change, in its own commit, saying what changed and by how much):

    .venv/bin/python tests/regression/record.py tests/regression/fixture_v2.json
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from replay import CASES, SEED, USER, replay


def main(out: Path) -> None:
    cases = []
    for method, blending, ticks, subtasks, prompt in CASES:
        case = {"method": method, "blending": blending, "ticks": ticks,
                "subtasks": list(subtasks), "prompt": prompt}  # fmt: skip
        rows, success, qpos = replay(case)
        cases.append(case | {"rows": rows, "success": success, "qpos": qpos})
        print(method, blending, len(rows), success, file=sys.stderr)
    out.write_text(json.dumps({"user": USER, "seed": SEED, "cases": cases}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
