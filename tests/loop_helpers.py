"""The tests' shared test doubles (one home: a fake repeated in two tests belongs here): a
closed-form Gaussian chunk policy, a constant detector, scripted gamepad frames, a loop on the
MuJoCo table, and a pickle that runs code when an unsafe loader reads it (imported by tests
through ``tests/conftest.py``, which puts this folder on ``sys.path``)."""

import os
import shlex
from pathlib import Path

import torch

from assistron.control.loop import LoopConfig, SharedAutonomyLoop
from assistron.core.interfaces import ActionLayout
from assistron.core.priors import gaussian_prior
from assistron.policies.base import FlowChunkPolicy
from assistron.sim import scene as S
from assistron.sim.robot import SimRobot
from assistron.teleop.devices import ScriptedTeleop
from assistron.teleop.ik import IKConfig, TwistIK
from assistron.teleop.mapping import axes_from_controls
from assistron.teleop.person import PersonInput


class GaussianChunkPolicy(FlowChunkPolicy):
    """A flow policy whose prior is a closed-form Gaussian over (H, D) chunks (15 x 32 like
    DROID by default; 50 x 32 like LeRobot's pi0.5 with ``horizon=50``).

    Executed dims are the first 8 in robot units (identity normalization); ``grip`` is the
    gripper value the chunks carry, i.e. the VLA's gripper intent; ``reach`` the mean velocity
    of joint 1 (rad/s; 0.2: the arm moves forward).
    """

    def __init__(
        self, grip: float = 1.0, nan: bool = False, horizon: int = 15, reach: float = 0.0
    ) -> None:
        self.layout = ActionLayout(horizon=horizon, action_dim=32)
        mean = torch.zeros(horizon, 32, dtype=torch.float64)
        mean[:, 0], mean[:, 7] = reach, grip
        self.prior = gaussian_prior(mean, 0.05, shape=(horizon, 32))
        self.nan = nan
        self.requests = []

    def encode(self, observation, prompt=None):
        assert observation["wrist_image"].shape == (224, 224, 3)
        return prompt

    def velocity_fn(self, features):
        def velocity(a, t):
            v = self.prior.velocity(a, t)
            return v * float("nan") if self.nan else v

        return velocity

    def sample_noise(self, batch=None, generator=None):
        return torch.randn(self.layout.horizon, 32, dtype=torch.float64, generator=generator)

    def plan(self, request):
        self.requests.append(request)
        return super().plan(request)

    def unnormalize(self, chunk):
        return chunk[..., :8]


class ConstantDetector:
    """p_it fixed above the threshold: the robot is always near an interaction."""

    def __init__(self, p: float = 0.9) -> None:
        self.p, self.calls = p, 0

    def predict(self, wrist_image, gripper_open):
        self.calls += 1
        return self.p


def frame(**controls):
    return axes_from_controls(**controls)


def make_loop(env, frames, policy=None, detector=None, method="assistron", **kw):
    ik = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="dls")
    device = ScriptedTeleop(frames, on_end=kw.pop("on_end", "idle"))
    cfg = LoopConfig(method=method, **kw)
    loop = SharedAutonomyLoop(
        SimRobot(env),
        policy,
        detector,
        PersonInput(device),
        ik,
        config=cfg,
        prompt="open the drawer",
    )
    loop.reset(seed=0)
    return loop


class UnsafePickle:
    """Pickles as a call that creates ``marker`` when unpickled by an unsafe loader: through
    ``os.system`` (``how="os.system"``), ``exec`` or ``builtins.open``."""

    def __init__(self, marker: Path, how: str = "os.system") -> None:
        self.how, self.marker = how, marker

    def __reduce__(self):
        if self.how == "os.system":
            return os.system, (f"touch {shlex.quote(str(self.marker))}",)
        if self.how == "exec":
            return exec, (f"open({str(self.marker)!r}, 'w').close()",)
        return open, (str(self.marker), "w")  # builtins.open creates the file
