"""Behaviour fixture: fixed seeds through Direct, VLA, Assistron and the assist-only blendings,
checked the same way on every CPU.

**Teacher-forced replay** (``replay.py``): every tick starts from the env snapshot the fixture
recorded before it, and that tick's decisions are compared: the mode, whether a chunk was
planned, whether the detector ran, ``p_it`` and the executed action. A free-running replay
cannot be held to this on another CPU: torch's float32 kernels differ in the last bits between
micro-architectures (AVX2 / AVX-512, Intel / AMD, thread counts) and the contact-rich
simulation amplifies a 1e-7 difference to 0.1 rad/s within a hundred ticks (measured: the same
seeds free-running under ATen's portable kernels differ by up to 0.08 rad/s and in 24
planning ticks of the Assistron case). Teacher-forced, a difference lasts one tick.

**Tolerance** (:data:`TOLERANCE`): 1e-4 rad/s on each executed joint velocity and 1e-4 on
``p_it``. ``record.py`` replays each new fixture under four other kernel paths (2 threads; ATen
default kernels; oneDNN at SSE4.1; all three at once) and stores the deviations it measured
(``verified`` in the fixture): for v8 at most 2.3e-6 rad/s and 6.6e-7 on ``p_it``, float32
rounding of one chunk or one detector pass; a fixture is refused unless every variant stays
below a tenth of the tolerance and makes the same decisions. A behaviour change is many orders
larger: 1e-4 rad/s for one tick moves a joint 7e-6 rad, while the changes the test below makes
(a threshold of the arbitration, a rule of the simulated user) change a decision or an action by
1.6e-3 rad/s and more (``test_a_behaviour_change_is_caught``).

History: v1 (``fixture_v1.json``, ``record_v1.py``) was recorded free-running before the
architecture refactor; v2-v6 (free-running, bit-exact on the recording CPU only) were replaced
by v7. ``fixture_v7``: the env recomputes the derived quantities (site poses, contacts) after
stepping (``SceneRecoveryEnv._physics_step``), so an observation is a function of the state
alone and a restored state observes exactly as the stepped one did (before, the user, the
cameras and the predicates saw the state one physics substep, 1/240 s, earlier); and the safety
filter's position limit brakes the simulated arm's servo target where it leads the joint (a
joint could settle on, or under load past, the model's range). ``fixture_v8``: the simulated
users of issue 27 (docs/calibration.md: the five bug fixes, among them one "open enough" for
the drawer and letting go before moving on, and the rules R1-R3); v7 replayed teacher-forced
under them first differs at tick 200 of Direct, 192 of Assistron, 104 and 68 of the
assist-only posterior and linear blendings; VLA and the other two blendings are unchanged.
``fixture_v9``: cameras render at the size their models read (x2, issue 28: the policy's input
changes from the first tick, 2e-3 rad/s at tick 0 of assist-only diffusion), and the simulated
person judges the robot wrong only in AUTO (``users.drive.robot_wrong``). ``fixture_v10``: the
default Sigma_u 5e-5 (was 0.005; ``interfaces.SIGMA_U_VAR``, docs/calibration.md).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from regression.replay import (
    TOLERANCE,
    VARIANTS,
    case_name,
    first_difference,
    load,
    replay,
    snapshots,
)

HERE = Path(__file__).parent


def _newest() -> tuple[int, Path]:
    """The newest teacher-forced fixture (a ``fixture_vN.json`` with its ``.npz``)."""
    found = {}
    for path in HERE.glob("fixture_v*.json"):
        match = re.fullmatch(r"fixture_v(\d+)\.json", path.name)
        if match and path.with_suffix(".npz").exists():
            found[int(match.group(1))] = path
    newest = max(found)
    return newest, found[newest]


VERSION, FIXTURE_PATH = _newest()
FIXTURE, ARRAYS = load(FIXTURE_PATH)
CASES = {case_name(c): c for c in FIXTURE["cases"]}


@pytest.mark.parametrize("name", sorted(CASES))
def test_teacher_forced_decisions_match_the_fixture(name):
    case = CASES[name]
    trace = replay(case, forced=snapshots(ARRAYS, name))
    assert first_difference(trace.rows, case["rows"], TOLERANCE) is None
    assert trace.success == case["success"]


def test_the_fixture_was_checked_under_other_kernels():
    verified = FIXTURE["verified"]
    assert set(verified) == set(VARIANTS)
    for variant in verified.values():
        assert set(variant) == set(CASES)
        for dev in variant.values():
            assert dev["difference"] is None
            assert dev["executed"] <= TOLERANCE.executed / 10
            assert dev["p_it"] <= TOLERANCE.p_it / 10


def test_teacher_forced_replay_holds_under_portable_kernels():
    """Another CPU's kernels, emulated: ATen's portable (non-vectorized) kernels in a child."""
    record = HERE / "record.py"
    only = {"REGRESSION_CASES": "assistron-posterior"}
    env = os.environ | VARIANTS["ATen default kernels"] | only
    cmd = [sys.executable, str(record), "--verify", str(FIXTURE_PATH), "ATen default kernels"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout)
    assert set(result) == {"assistron-posterior"}
    for dev in result.values():
        assert dev["difference"] is None, dev
        assert dev["executed"] <= TOLERANCE.executed


def _first_difference_with(monkeypatch, name: str, ticks: int, patch) -> str | None:
    patch(monkeypatch)
    case = CASES[name]
    trace = replay(case, forced=snapshots(ARRAYS, name)[:ticks])
    return first_difference(trace.rows, case["rows"][:ticks], TOLERANCE)


def test_a_behaviour_change_is_caught(monkeypatch):
    """A threshold of the arbitration (``tau_it`` 0.5 -> 0.7: the first handover, at p_it
    0.64, does not happen) and a rule of the simulated user (the person lines up above the
    grasp point within 1 cm instead of 1.5: the executed action differs by 1.6e-3 rad/s at
    tick 172 of Direct) are each reported by the replay."""
    from assistron.control.arbitration import rules
    from assistron.users import intent

    def raise_tau(mp):
        real = rules.intervention_indicator

        def changed(p_it, cached, q_grip, active, tau_it=0.5, eps=0.5):
            return real(p_it, cached, q_grip, active, 0.7, eps)

        mp.setattr(rules, "intervention_indicator", changed)  # where the arbiter reads it

    found = _first_difference_with(monkeypatch, "assistron-posterior", 120, raise_tau)
    assert found is not None and "mode" in found
    monkeypatch.undo()
    align = _first_difference_with(
        monkeypatch, "direct-posterior", 200, lambda mp: mp.setattr(intent, "DESCEND_ALIGN_M", 0.01)
    )
    assert align is not None and "executed" in align


def test_the_recorder_names_the_next_fixture_version():
    from regression import record

    assert f"fixture_v{VERSION + 1}.json" in record.usage()
