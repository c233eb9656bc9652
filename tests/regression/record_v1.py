"""Record the behaviour fixture with the pre-refactor API (wave 1). Kept for provenance only."""

import json
import sys
from pathlib import Path

import torch
import triton  # noqa: F401  (load before any EGL context: see assistron.util.gl)

from assistron.experiments.harness import EpisodeSpec, Models, build_loop
from assistron.users.simulated import population

CASES = [
    # (method, blending, ticks, subtasks, initial prompt)
    ("direct", "posterior", 300, ("open_drawer", "grape_in_drawer"), ""),
    ("vla", "posterior", 300, ("open_drawer", "grape_in_drawer"), ""),
    ("assistron", "posterior", 450, ("open_drawer", "grape_in_drawer"), ""),
    ("assist_only", "posterior", 150, ("grape_in_drawer",), "put the grape in the drawer"),
    ("assist_only", "linear", 100, ("grape_in_drawer",), "put the grape in the drawer"),
    ("assist_only", "diffusion", 100, ("grape_in_drawer",), "put the grape in the drawer"),
    ("assist_only", "direct", 100, ("grape_in_drawer",), "put the grape in the drawer"),
]


def main(out: Path) -> None:
    torch.set_num_threads(1)
    user = population(17, seed=100)[0]
    models = Models.resolve()
    cases = []
    for method, blending, ticks, subtasks, prompt in CASES:
        spec = EpisodeSpec(method, user, 100, subtasks, blending, 420.0, prompt)
        env, _, loop = build_loop(spec, models)
        loop.reset(seed=spec.seed)
        rows = []
        for _ in range(ticks):
            rec = loop.step()
            rows.append(
                {
                    "executed": rec.executed,
                    "mode": rec.mode,
                    "p_it": rec.p_it,
                    "replanned": rec.replanned,
                }
            )
            if loop.done:
                break
        cases.append(
            {
                "method": method,
                "blending": blending,
                "ticks": ticks,
                "subtasks": list(subtasks),
                "prompt": prompt,
                "rows": rows,
                "success": dict(loop.info.get("success", {})),
                "qpos": env.data.qpos.tolist(),
            }
        )
        env.close()
        modes = {m: sum(r["mode"] == m for r in rows) for m in ("auto", "assist", "voice", "stop")}
        print(method, blending, len(rows), modes, cases[-1]["success"], file=sys.stderr)
    out.write_text(json.dumps({"user": user.name, "seed": 100, "cases": cases}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
