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
final success unchanged. ``fixture_v5_amd.json``: the same code (behaviour v5) recorded on an
AMD EPYC (``cpu.py``): each fixture records its CPU, and the test checks the fixture of this
CPU's vendor (the torch-free cases on any CPU). ``fixture_v6.json`` (recorded on an AMD EPYC;
on other CPUs only the torch-free cases are checked until someone records there): the
simulated user's handover rule (``users.drive.in_handover``) counts only a *switch* to ASSIST
while the person was idle as a handover, not ASSIST that the hold keeps on after the person's
own input (before, each such pause made the person drive on until their next gripper press):
only Assistron changes, from tick 156; AUTO 85 instead of 50 of its 450 ticks, ASSIST 285
instead of 320; final success unchanged; Direct, VLA and the blendings identical.
"""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from regression.cpu import this_cpu
from regression.replay import replay

HERE = Path(__file__).parent
TORCH_FREE = ("direct-posterior", "assist_only-direct")  # no policy, no detector: any CPU


def _fixtures() -> tuple[int, list[dict]]:
    """The newest behaviour version and its fixtures (one per CPU it was recorded on)."""
    found: dict[int, list[dict]] = {}
    for path in HERE.glob("fixture_v*.json"):
        version = int(re.match(r"fixture_v(\d+)", path.name).group(1))  # type: ignore[union-attr]
        data = json.loads(path.read_text())
        if "cpu" in data:  # fixture_v1 (before the refactor) records no CPU: history only
            found.setdefault(version, []).append(data | {"file": path.name})
    newest = max(found)
    return newest, found[newest]


VERSION, FIXTURES = _fixtures()
CPU = this_cpu()
MINE = next((f for f in FIXTURES if f["cpu"]["vendor"] == CPU["vendor"]), None)
FIXTURE = MINE or FIXTURES[0]
CASES = {f"{c['method']}-{c['blending']}": c for c in FIXTURE["cases"]}


@pytest.mark.parametrize("name", sorted(CASES))
def test_reproduces_fixture(name):
    if MINE is None and name not in TORCH_FREE:
        pytest.skip(
            f"behaviour v{VERSION} was recorded on {[f['cpu']['model'] for f in FIXTURES]}; "
            f"torch's float32 kernels differ on {CPU['model']} (tests/regression/cpu.py): "
            f"record it here with tests/regression/record.py fixture_v{VERSION}_<vendor>.json"
        )
    case = CASES[name]
    rows, success, qpos = replay(case)
    want = case["rows"]
    assert len(rows) == len(want)
    for i, (got, exp) in enumerate(zip(rows, want, strict=True)):
        assert got["mode"] == exp["mode"], f"tick {i}: mode"
        assert got["replanned"] == exp["replanned"], f"tick {i}: replanned"
        np.testing.assert_allclose(
            got["executed"],
            exp["executed"],
            rtol=0,
            atol=1e-9,
            err_msg=f"tick {i}: executed action",
        )
        p_exp = exp["p_it"]
        if p_exp is None or (isinstance(p_exp, float) and math.isnan(p_exp)):
            assert got["p_it"] is None, f"tick {i}: p_it was not evaluated"
        else:
            # p_it is a float32 network output: its last bits follow the convolution
            # algorithm (the memory format, the CPU's kernels); the decisions it drives
            # (mode, replanned) and the executed actions are held to 1e-9 above
            assert got["p_it"] == pytest.approx(p_exp, abs=1e-6), f"tick {i}: p_it"
    assert success == case["success"]
    np.testing.assert_allclose(qpos, case["qpos"], rtol=0, atol=1e-9)


def test_the_cpu_independent_cases_agree_across_the_recorded_cpus():
    for name in TORCH_FREE:
        cases = [
            next(c for c in f["cases"] if f"{c['method']}-{c['blending']}" == name)
            for f in FIXTURES
        ]
        for other in cases[1:]:
            assert other["rows"] == cases[0]["rows"], name


def test_the_recorder_names_the_current_fixture_version():
    from regression import record

    text = record.usage()
    assert f"fixture_v{VERSION + 1}.json" in text and f"fixture_v{VERSION}_<vendor>.json" in text
