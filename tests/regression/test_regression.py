"""Behaviour fixture: fixed seeds through Direct, VLA, Assistron and the assist-only blendings.

``fixture_v1.json`` was recorded with the code before the architecture refactor
(``record_v1.py``, same user, seed and shipped models); the refactored system must reproduce
every executed action within 1e-9, every mode and p_it, and the final success and state.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from assistron.experiments.harness import EpisodeSpec, build_episode
from assistron.system import Models
from assistron.users.profiles import population

FIXTURE = json.loads((Path(__file__).parent / "fixture_v1.json").read_text())
CASES = {f"{c['method']}-{c['blending']}": c for c in FIXTURE["cases"]}


def replay(case: dict) -> tuple[list[dict], dict, list[float]]:
    torch.set_num_threads(1)
    user = population(17, seed=FIXTURE["seed"])[0]
    assert user.name == FIXTURE["user"]
    spec = EpisodeSpec(case["method"], user, FIXTURE["seed"], tuple(case["subtasks"]),
                       case["blending"], 420.0, case["prompt"])  # fmt: skip
    system = build_episode(spec, Models())
    try:
        loop = system.loop
        loop.reset(seed=spec.seed)
        rows = []
        for _ in range(case["ticks"]):
            rec = loop.step()
            rows.append({"executed": rec.executed, "mode": rec.mode.value, "p_it": rec.p_it,
                         "replanned": rec.replanned})  # fmt: skip
            if loop.done:
                break
        return rows, dict(loop.info.get("success", {})), system.env.data.qpos.tolist()
    finally:
        system.close()


@pytest.mark.parametrize("name", sorted(CASES))
def test_reproduces_fixture(name):
    case = CASES[name]
    rows, success, qpos = replay(case)
    want = case["rows"]
    assert len(rows) == len(want)
    for i, (got, exp) in enumerate(zip(rows, want, strict=True)):
        assert got["mode"] == exp["mode"], f"tick {i}: mode"
        assert got["replanned"] == exp["replanned"], f"tick {i}: replanned"
        np.testing.assert_allclose(got["executed"], exp["executed"], rtol=0, atol=1e-9,
                                   err_msg=f"tick {i}: executed action")  # fmt: skip
        p_exp = exp["p_it"]
        if p_exp is None or (isinstance(p_exp, float) and math.isnan(p_exp)):
            assert got["p_it"] is None, f"tick {i}: p_it was not evaluated"
        else:
            assert got["p_it"] == pytest.approx(p_exp, abs=1e-9), f"tick {i}: p_it"
    assert success == case["success"]
    np.testing.assert_allclose(qpos, case["qpos"], rtol=0, atol=1e-9)
