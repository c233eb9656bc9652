"""The loop feeds the ``agree`` ASSIST hold (issue 22): on the hold's idle steps it runs the
detector and the prior's unguided chunk, and returns to AUTO at once when the prior goes the
person's way; the default timer is untouched."""

import numpy as np
import pytest
import torch

from assistron.control.arbitration import ArbitrationConfig
from assistron.core.priors import gaussian_prior
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.teleop.ik import IKConfig, TwistIK
from loop_helpers import ConstantDetector, GaussianChunkPolicy, frame, make_loop


@pytest.fixture(scope="module")
def env():
    e = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield e
    e.close()


def _prior_along_the_stick(env, sign: float) -> GaussianChunkPolicy:
    """A prior whose chunks move the joints the way the stick (+x) does (sign 1) or back."""
    env.reset(seed=0)
    ik = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="dls")
    qd = ik.solve(np.asarray(env.data.qpos), np.array([0.1, 0, 0, 0, 0, 0]))
    policy = GaussianChunkPolicy(grip=0.0)
    mean = torch.zeros(15, 32, dtype=torch.float64)
    mean[:, :7] = torch.as_tensor(sign * qd / np.linalg.norm(qd) * 0.3)
    policy.prior = gaussian_prior(mean, 0.01, shape=(15, 32))
    return policy


def _modes(env, rule: str, sign: float):
    frames = [frame(left=(0.0, 1.0))] * 5 + [frame()] * 20
    arb = ArbitrationConfig(assist_hold_rule=rule)
    detector = ConstantDetector(0.1)
    loop = make_loop(env, frames, _prior_along_the_stick(env, sign), detector, arbitration=arb)
    return [loop.step().mode for _ in frames], detector.calls


def test_agree_hold_hands_back_at_once_when_the_prior_goes_the_persons_way(env):
    modes, calls = _modes(env, "agree", +1.0)
    assert modes[1:5] == ["assist"] * 4
    assert modes[5] == "auto"  # the first idle step: nothing interacts, the prior agrees
    assert calls >= 1


def test_agree_hold_keeps_assist_while_the_prior_would_go_elsewhere(env):
    modes, _ = _modes(env, "agree", -1.0)
    hold = ArbitrationConfig().assist_hold_steps
    assert modes[5 : 5 + hold] == ["assist"] * hold and modes[5 + hold] == "auto"


def test_timer_hold_is_unchanged_by_an_agreeing_prior(env):
    modes, _ = _modes(env, "timer", +1.0)
    hold = ArbitrationConfig().assist_hold_steps
    assert modes[5 : 5 + hold] == ["assist"] * hold and modes[5 + hold] == "auto"


def test_until_agree_hold_waits_past_the_timer_while_the_prior_would_go_elsewhere(env):
    frames = [frame(left=(0.0, 1.0))] * 5 + [frame()] * 30
    arb = ArbitrationConfig(assist_hold_rule="until_agree", assist_hold_max_steps=25)
    loop = make_loop(
        env, frames, _prior_along_the_stick(env, -1.0), ConstantDetector(0.1), arbitration=arb
    )
    modes = [loop.step().mode for _ in frames]
    assert modes[5 : 5 + 25] == ["assist"] * 25  # past the 15-step timer: the prior disagrees
    assert modes[5 + 25] == "auto"  # the cap
    assert all(np.abs(r.executed[:7]).max() == 0 for r in loop.records[6:30])  # held still


def test_backoff_hold_through_the_loop_doubles_after_a_retake_and_holds_still(env):
    drive, idle = [frame(left=(0.0, 1.0))] * 5, [frame()]
    frames = drive + idle * 17 + drive + idle * 40  # let go; AUTO 2 steps; take it back
    arb = ArbitrationConfig(assist_hold_rule="backoff")
    loop = make_loop(
        env, frames, _prior_along_the_stick(env, -1.0), ConstantDetector(0.1), arbitration=arb
    )
    modes = [loop.step().mode for _ in frames]
    hold = ArbitrationConfig().assist_hold_steps
    assert modes[5 : 5 + hold] == ["assist"] * hold and modes[5 + hold] == "auto"
    back = 5 + 17 + 5  # the second let-go: a retake came 2 steps after AUTO resumed
    assert modes[back : back + 2 * hold] == ["assist"] * (2 * hold)
    assert modes[back + 2 * hold] == "auto"
    held = loop.records[back + 1 : back + 2 * hold]
    assert all(np.abs(r.executed[:7]).max() == 0 for r in held)  # the arm waits, still


def test_an_unresolved_gripper_intent_hands_over_through_the_loop_when_asked_to(env):
    from loop_helpers import GaussianChunkPolicy as Prior

    def modes(limit):
        arb = ArbitrationConfig(handover_cooldown_steps=0, intent_handover_steps=limit)
        frames = [frame()] * 20  # the person idle; the prior wants the gripper closed
        loop = make_loop(env, frames, Prior(grip=1.0), ConstantDetector(0.1), arbitration=arb)
        return [loop.step().mode for _ in frames]

    assert modes(None) == ["auto"] * 20  # the detector never fires: the paper's loop waits
    got = modes(10)  # the intent reaches the arbiter with the tick after the chunk
    assert got[:10] == ["auto"] * 10 and got[10:] == ["assist"] * 10  # until someone grasps
