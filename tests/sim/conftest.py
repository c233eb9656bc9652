"""Shared fixtures of the sim tests: one camera-less env per module (compiling is ~0.3 s)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest

from assistron.sim.env import EnvConfig, SceneRecoveryEnv


@pytest.fixture(scope="module")
def blind_env():
    """Env without cameras (fast); reset it in each test."""
    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield env
    env.close()
