"""assistron.control.loop: Algorithm 1 wired to the MuJoCo table, a policy, a detector and a
device."""

import numpy as np
import pytest

from assistron.control.loop import LoopConfig
from assistron.core.interfaces import ChunkPolicy, Mode
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from loop_helpers import ConstantDetector, GaussianChunkPolicy, frame, make_loop


@pytest.fixture(scope="module")
def env():
    e = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield e
    e.close()


def test_handover_at_predicted_grasp_and_return_after_user_grasps(env):
    idle = frame()
    press_a = frame(pressed=("a",))
    frames = [idle] * 4 + [press_a] * 8 + [idle] * 20
    loop = make_loop(env, frames, GaussianChunkPolicy(grip=1.0), ConstantDetector(0.9))
    modes = [loop.step().mode for _ in range(len(frames))]
    # tick 0 plans a chunk whose gripper intent (1.0) differs from the open gripper: with
    # p_it > 0.5 the next tick hands over (I_ia); the user grasps, the discrepancy closes, and
    # after the default 1 s ASSIST hold (15 idle ticks) the loop returns to AUTO
    hold = loop.config.arbitration.assist_hold_steps
    assert modes[0] == "auto" and modes[1] == "assist"
    assert "assist" in modes[4:12] and all(m == "assist" for m in modes[12 : 12 + hold])
    assert modes[-1] == "auto"
    idle_assist = [r for r in loop.records[1:4] if r.mode == "assist"]
    assert idle_assist and all(np.all(np.array(r.executed[:7]) == 0) for r in idle_assist)
    assert loop.records[-1].executed[7] == 1.0  # the user's grasp holds
    assert float(loop.obs["gripper_position"][0]) > 0.3


def test_vla_never_actuates_the_gripper_in_assistron(env):
    loop = make_loop(env, [frame()] * 10, GaussianChunkPolicy(grip=1.0), ConstantDetector(0.1))
    recs = [loop.step() for _ in range(10)]
    assert all(r.mode == "auto" for r in recs)  # p_it low: no handover
    assert all(r.executed[7] == 0.0 for r in recs)  # the intent is cached, never executed


def test_vla_baseline_has_full_authority_over_the_gripper(env):
    loop = make_loop(env, [frame()] * 3, GaussianChunkPolicy(grip=1.0), None, method="vla")
    recs = [loop.step() for _ in range(3)]
    assert all(abs(r.executed[7] - 1.0) < 0.2 for r in recs)


def test_nan_policy_holds_the_arm_and_says_why(env):
    loop = make_loop(env, [frame()] * 3, GaussianChunkPolicy(nan=True), ConstantDetector(0.1))
    rec = loop.step()
    assert np.all(np.array(rec.executed[:7]) == 0)
    assert any("NaN" in e for e in rec.events)


def test_direct_joystick_moves_the_tcp_along_the_stick(env):
    frames = [frame(left=(0.0, 1.0))] * 15  # left stick up = +x in the base frame
    loop = make_loop(env, frames, method="direct")
    site = env.model.site(S.TCP_SITE).id
    start = env.data.site_xpos[site].copy()
    for _ in frames:
        loop.step()
    moved = env.data.site_xpos[site] - start
    assert moved[0] > 0.05 and abs(moved[1]) < 0.02 and abs(moved[2]) < 0.02


def test_disconnected_device_stops_the_arm_and_latches(env):
    frames = [frame(left=(0.0, 1.0))] * 3
    loop = make_loop(env, frames, GaussianChunkPolicy(), ConstantDetector(0.1), on_end="disconnect")
    recs = [loop.step() for _ in range(6)]
    assert recs[3].mode == "stop" and recs[-1].mode == "stop"
    assert all(np.all(np.array(r.executed[:7]) == 0) for r in recs[3:])
    assert any("arm stopped" in e for e in recs[3].events)


def test_detector_runs_only_when_it_can_trigger(env):
    det = ConstantDetector(0.1)
    loop = make_loop(
        env, [frame()] * 10, GaussianChunkPolicy(grip=0.0), det, detector_every_step=False
    )
    for _ in range(10):
        loop.step()
    assert det.calls == 0  # intent 0 == open gripper: I_ia = 0 whatever p_it is
    assert all(r.p_it is None for r in loop.records)
    # the log says p_it was not evaluated instead of quoting a value never computed
    assert all("p_it not evaluated" in r.reason for r in loop.records if r.mode is Mode.AUTO)


def test_detector_is_skipped_while_the_user_decides_the_mode(env):
    """I_user = 1 sets I_int = 1 whatever p_it is: no detector call while the user drives."""
    det = ConstantDetector(0.9)
    frames = [frame(left=(0.0, 1.0))] * 6 + [frame()] * 22
    loop = make_loop(env, frames, GaussianChunkPolicy(grip=1.0), det, detector_every_step=False)
    recs = [loop.step() for _ in range(len(frames))]
    driving = [r for r in recs[:6] if r.i_user]
    assert driving and all(r.mode is Mode.ASSIST and r.p_it is None for r in driving)
    # the ASSIST hold decides the mode for its 15 idle ticks: no detector call either
    hold = loop.config.arbitration.assist_hold_steps
    assert all(r.mode is Mode.ASSIST and r.p_it is None for r in recs[6 : 6 + hold])
    assert det.calls >= 1 and all(r.p_it == 0.9 for r in recs[6 + hold + 1 :])


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="unknown method"):
        LoopConfig(method="teleport")
    with pytest.raises(ValueError, match="sigma_u_var"):
        LoopConfig(sigma_u_var=0.0)


def test_a_50_step_chunk_runs_through_auto_and_assist(env):
    """The loop takes the chunk layout from the policy: pi0.5's 50 x 32 works unchanged."""
    policy = GaussianChunkPolicy(grip=0.0, horizon=50)
    assert isinstance(policy, ChunkPolicy)
    frames = [frame()] * 12 + [frame(left=(0.0, 1.0))] * 6
    loop = make_loop(env, frames, policy, ConstantDetector(0.1), open_loop_steps=10)
    recs = [loop.step() for _ in range(len(frames))]
    auto = [r for r in recs if r.mode is Mode.AUTO]
    assist = [r for r in recs if r.mode is Mode.ASSIST]
    assert len(auto) == 12 and len(assist) == 6
    assert [r.replanned for r in auto] == [i % 10 == 0 for i in range(12)]  # 10 open-loop steps
    assert sum(r.replanned for r in assist) == 3  # guided re-plan every 2 ticks
    guided = [q.guidance for q in policy.requests if q.guidance is not None]
    assert len(guided) == 3 and all(g.qd.shape == (7,) for g in guided)
    assert all(np.all(np.isfinite(r.executed)) for r in recs)
    moving = [r for r in assist if np.any(np.array(r.executed[:7]) != 0)]
    assert moving  # the guided chunk moves the arm


def test_open_loop_steps_beyond_the_horizon_name_the_fix(env):
    with pytest.raises(ValueError, match="exceeds the policy's chunk horizon 4"):
        make_loop(env, [frame()], GaussianChunkPolicy(horizon=4), ConstantDetector(0.1))
