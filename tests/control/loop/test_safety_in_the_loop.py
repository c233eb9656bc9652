"""The safety layer acting through the real loop: watchdog, latched e-stop, workspace box.

Each test drives the MuJoCo table through ``SharedAutonomyLoop`` (and, for timing,
``RealtimeRunner`` with an injected clock) and checks what reached the robot.
"""

import numpy as np
import pytest

from assistron.assembly.realtime import RealtimeRunner
from assistron.assembly.system import build_ik, tcp_position_fn
from assistron.control.loop import LoopConfig, SharedAutonomyLoop
from assistron.control.safety import SafetyConfig
from assistron.core.interfaces import Mode, UserInput
from assistron.errors import PolicyUnavailableError
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.sim.robot import SimRobot
from loop_helpers import ConstantDetector, GaussianChunkPolicy

FORWARD = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])


class Script:
    """A user that replays a list of inputs (or exceptions), then idles."""

    def __init__(self, inputs):
        self.inputs = list(inputs)

    def read(self, observation, now, mode=None):
        item = self.inputs.pop(0) if self.inputs else UserInput()
        if isinstance(item, Exception):
            raise item
        return item


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


@pytest.fixture(scope="module")
def env():
    e = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield e
    e.close()


def make(env, user, policy=None, detector=None, method="assistron", **cfg):
    robot = SimRobot(env)
    kin = robot.spec.kinematics()
    loop = SharedAutonomyLoop(
        robot,
        policy,
        detector,
        user,
        build_ik(kin, robot.spec),
        LoopConfig(method=method, **cfg),
        prompt="open the drawer",
        tcp_fn=tcp_position_fn(kin, robot.kinematic_state),
    )
    loop.reset(seed=0)
    return loop


def joint_speed(rec):
    return float(np.max(np.abs(rec.executed[:7])))


def test_a_stalled_policy_stops_the_arm_within_two_control_periods(env):
    clock = FakeClock()

    class Stalls(GaussianChunkPolicy):
        def plan(self, request):
            if len(self.requests) == 2:  # the third chunk takes half a second
                clock.t += 0.5
            return super().plan(request)

    loop = make(env, Script([]), Stalls(grip=0.0), ConstantDetector(0.1))
    runner = RealtimeRunner(loop, clock=clock, sleep=clock.sleep)
    records = []
    while len(records) < 40:
        records += runner.tick()
    stall = next(i for i, r in enumerate(records) if "robot side" in r.reason)
    coast = [r for r in records[stall:] if "robot side" in r.reason]
    assert len(coast) == 6  # 0.5 s = 7.5 periods: the late tick itself + 6 whole periods
    assert [joint_speed(r) > 0 for r in coast[:3]] == [True, True, False]  # 2 periods, then 0
    assert all(joint_speed(r) == 0 for r in coast[2:])
    assert any("stale command" in e for r in coast for e in r.events)
    assert runner.stats.missed == 1 and runner.stats.coasted == 6
    assert records[stall + 6].mode is Mode.AUTO and records[stall + 6].replanned  # re-plans


def test_an_unavailable_policy_holds_the_arm_at_once_and_recovers(env):
    class Flaky(GaussianChunkPolicy):
        def plan(self, request):
            if 1 <= len(self.requests) <= 3:
                self.requests.append(request)
                raise PolicyUnavailableError("policy server ws://gpu:8000 did not answer in 1.0 s")
            return super().plan(request)

    loop = make(env, Script([]), Flaky(grip=0.0), ConstantDetector(0.1), open_loop_steps=2)
    recs = [loop.step() for _ in range(12)]
    failed = [r for r in recs if any("did not answer" in e for e in r.events)]
    assert failed and all(joint_speed(r) == 0 for r in failed)  # still on the failing tick
    assert joint_speed(recs[-1]) > 0  # served again: it moves again
    # the watchdog saw no fresh command while the policy was down
    assert any("stale command" in v for r in recs for v in r.violations)


@pytest.mark.parametrize("method", ["direct", "assistron"])
def test_a_device_that_fails_once_latches_the_estop_until_the_person_resets(env, method):
    drive = UserInput(twist=FORWARD)
    inputs = [drive] * 3 + [RuntimeError("USB unplugged")] + [drive] * 5
    inputs += [UserInput(reset=True)] + [drive] * 4
    kw = (
        {}
        if method == "direct"
        else {"policy": GaussianChunkPolicy(grip=0.0), "detector": ConstantDetector(0.1)}
    )
    loop = make(env, Script(inputs), method=method, **kw)
    recs = [loop.step() for _ in range(len(inputs))]
    assert all(joint_speed(r) > 0 for r in recs[:3])
    stopped = recs[3:9]
    assert all(r.mode is Mode.STOP and joint_speed(r) == 0 for r in stopped)  # latched
    assert any("user input failed: USB unplugged" in e for e in recs[3].events)
    assert any("cleared by the person" in e for e in recs[9].events)
    assert all(joint_speed(r) > 0 for r in recs[10:])  # moves again only after the reset


def test_a_command_that_leaves_the_workspace_box_is_stopped(env):
    env.reset(seed=0)
    tcp = env.data.site_xpos[env.model.site(S.TCP_SITE).id].copy()
    upper = (tcp[0] + 0.03, 0.7, 1.0)
    safety = SafetyConfig(workspace_upper=upper)
    loop = make(env, Script([UserInput(twist=FORWARD)] * 30), method="direct", safety=safety)
    recs = [loop.step() for _ in range(30)]
    x = env.data.site_xpos[env.model.site(S.TCP_SITE).id][0]
    assert x <= upper[0] + 0.005  # the arm stopped at the box face
    blocked = [r for r in recs if any("outside workspace box" in v for v in r.violations)]
    assert blocked and all(joint_speed(r) == 0 for r in blocked)
    assert joint_speed(recs[0]) > 0  # inside the box the command passed


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("raise", "policy failed (ZeroDivisionError"),
        ("shape", "has shape (3, 8)"),
        ("inf", "NaN/Inf"),
    ],
)
def test_a_faulty_policy_holds_the_arm_and_the_loop_lives_on(env, fault, message):
    class Faulty(GaussianChunkPolicy):
        def plan(self, request):
            chunk = super().plan(request)
            if len(self.requests) == 2:
                if fault == "raise":
                    return 1 / 0
                return chunk[:3] if fault == "shape" else chunk * np.inf
            return chunk

    loop = make(env, Script([]), Faulty(grip=0.0), ConstantDetector(0.1), open_loop_steps=2)
    recs = [loop.step() for _ in range(6)]
    bad = [r for r in recs if any(message in e for e in r.events)]
    assert len(bad) == 1 and joint_speed(bad[0]) == 0
    assert joint_speed(recs[-1]) > 0  # the next chunk moves the arm again


@pytest.mark.parametrize("fault", ["raise", "nan"])
def test_a_faulty_detector_means_no_automatic_handover(env, fault):
    class Faulty:
        def predict(self, wrist_image, gripper_open):
            if fault == "raise":
                raise RuntimeError("CUDA error")
            return float("nan")

    loop = make(env, Script([]), GaussianChunkPolicy(grip=1.0), Faulty())
    recs = [loop.step() for _ in range(5)]
    assert all(r.mode is Mode.AUTO and r.p_it is None for r in recs)
    assert any("no automatic handover" in e for r in recs for e in r.events)


def test_the_pads_estop_and_reset_buttons_latch_and_clear_through_the_loop(env):
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.mapping import axes_from_controls
    from assistron.teleop.person import PersonInput

    push = axes_from_controls(left=(0.0, 1.0))
    frames = [push] * 3 + [axes_from_controls(left=(0.0, 1.0), pressed=("back",))] + [push] * 4
    frames += [axes_from_controls(pressed=("start",))] + [push] * 3
    loop = make(env, PersonInput(ScriptedTeleop(frames)), method="direct")
    recs = [loop.step() for _ in frames]
    assert all(joint_speed(r) > 0 for r in recs[:3])
    assert all(r.mode is Mode.STOP and joint_speed(r) == 0 for r in recs[3:8])
    assert any("e-stop pressed" in e for e in recs[3].events)
    assert any("cleared by the person" in e for e in recs[8].events)
    assert all(joint_speed(r) > 0 for r in recs[9:])


class PushJoint4(GaussianChunkPolicy):
    """A VLA whose every chunk drives joint 4 up at full speed, into its upper limit."""

    def plan(self, request):
        chunk = np.zeros((self.layout.horizon, 8))
        chunk[:, 3] = 2.0
        return chunk


def test_a_policy_driving_a_joint_into_its_limit_stops_short_of_the_models_range(env):
    """The simulated arm's position servo target leads the measured joint by about a tenth of a
    second of motion: braking on the measured position alone let the target reach the range
    and the joint settle on it (or, loaded, past it). Braking on the farther of the two keeps
    the joint out of the margin band."""
    from assistron.sim.robot import SIM_PANDA

    box = {"workspace_lower": (-9.0, -9.0, -9.0), "workspace_upper": (9.0, 9.0, 9.0)}
    safety = SafetyConfig.for_robot(SIM_PANDA, **box)  # the joint limit alone
    loop = make(env, Script([]), policy=PushJoint4(), method="vla", safety=safety)
    upper = safety.upper[3]
    worst = max((loop.step(), float(env.data.qpos[env._arm_qadr][3]))[1] for _ in range(60))
    assert worst > upper - 2 * safety.position_margin  # it did reach the limit's band
    assert worst <= upper - safety.position_margin / 2


class FaultingRobot:
    """The MuJoCo table's robot, reporting a fault (as a real arm's frozen clock or stale
    camera) on the ticks in ``faulty``."""

    def __init__(self, robot, faulty):
        self.robot, self.faulty, self.k = robot, set(faulty), 0

    def __getattr__(self, name):
        return getattr(self.robot, name)

    def act(self, command, hold_s):
        from dataclasses import replace

        step = self.robot.act(command, hold_s)
        self.k += 1
        return replace(step, faults=("arm state frozen: test",)) if self.k in self.faulty else step


def test_a_robot_fault_holds_the_arm_at_once_without_latching_and_motion_resumes(env):
    """Mid-push, the robot reports a fault for ticks 20-24: the next command is zero at once
    (not ramped down by the acceleration limit), the reason says why, the e-stop is not
    latched, and the person's push moves the arm again once the faults stop."""
    push = UserInput(twist=FORWARD)
    loop = make(env, Script([push] * 40), method="direct")
    loop.robot = FaultingRobot(loop.robot, range(20, 25))
    records = [loop.step() for _ in range(40)]
    assert joint_speed(records[19]) > 0.02  # pushing
    held = [i for i, r in enumerate(records) if r.reason.startswith("holding: arm state frozen")]
    assert held == list(range(20, 25))
    assert all(joint_speed(records[i]) == 0 for i in held)  # zero at the first faulty tick
    assert not loop.safety.estopped
    assert joint_speed(records[-1]) > 0.02  # moving again
