"""Behaviour fixture: fixed seeds through Direct, VLA, Assistron and the assist-only blendings.

``fixture_v1.json`` was recorded with the code before the architecture refactor
(``record_v1.py``); the refactored system reproduced it within 1e-9. ``fixture_v2.json``
(``record.py``) was re-recorded for one deliberate change: the simulated user's descent
adjustment acts on the twist it already has instead of a Jacobian round trip (Direct differs
from tick 225 by at most 1.9e-4 rad/s, Assistron from tick 100 by at most 4.6e-3 rad/s; modes
and success unchanged). The system must reproduce every executed action within 1e-9, every
mode and p_it, and the final success and state. ``fixture_v3.json``: the teleop IK pulls its
null-space motion toward the home posture (``SystemConfig.ik_posture_gain = 0.5``): every
joystick-driven case differs from tick 0 (Direct by up to 0.16 rad/s, the linear blend up to
0.23), Assistron's modes from tick 90; VLA alone unchanged; final success unchanged.
``fixture_v4.json``: the simulated population calibrated on Direct (users/profiles.py;
docs/calibration.md): user00 is slower and steadier (Direct now opens the drawer within the
300 ticks; every joystick-driven case differs from tick 0); VLA alone unchanged.
``fixture_v5.json``: the arbitration timers on by default (1 s ASSIST hold, 2 s handover
cooldown; docs/experiments.md): only Assistron changes, from tick 155 (its first return to AUTO);
final success unchanged.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from regression.replay import replay

FIXTURE = json.loads((Path(__file__).parent / "fixture_v5.json").read_text())
CASES = {f"{c['method']}-{c['blending']}": c for c in FIXTURE["cases"]}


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
