"""The wall-time delay wrapper: the same chunk, later; the wrapped policy's attributes; a bad
spec named; ``SystemConfig.policy_delay`` wraps the built policy."""

import time

import numpy as np
import pytest
import torch

from assistron.core.interfaces import ChunkRequest
from assistron.errors import ConfigError
from assistron.policies.delayed import DelayedPolicy
from loop_helpers import GaussianChunkPolicy


def _request():
    obs = {"wrist_image": np.zeros((224, 224, 3), np.uint8)}
    return ChunkRequest(obs, "open", None, 4, generator=torch.Generator().manual_seed(0))


def test_the_same_chunk_arrives_after_the_delay():
    inner = GaussianChunkPolicy()
    slow = DelayedPolicy(inner, "0.15")
    t0 = time.perf_counter()
    got = slow.plan(_request())
    assert time.perf_counter() - t0 >= 0.15
    np.testing.assert_array_equal(got, GaussianChunkPolicy().plan(_request()))
    assert slow.layout is inner.layout and slow.requests is inner.requests  # delegated


def test_a_random_delay_is_seeded_and_a_bad_spec_is_named():
    a = DelayedPolicy(GaussianChunkPolicy(), "lognormal:0.01,0.5", seed=3)
    b = DelayedPolicy(GaussianChunkPolicy(), "lognormal:0.01,0.5", seed=3)
    draws = [(a.delay.draw(a._rng), b.delay.draw(b._rng)) for _ in range(5)]
    assert all(x == y for x, y in draws) and len({x for x, _ in draws}) == 5
    with pytest.raises(ConfigError, match="lognormal:MEDIAN,SIGMA"):
        DelayedPolicy(GaussianChunkPolicy(), "fast")


def test_the_system_config_wraps_the_policy():
    from assistron.assembly.system import SystemConfig, build_system
    from assistron.control.loop import LoopConfig
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.person import PersonInput

    with pytest.raises(ConfigError, match="seconds"):
        SystemConfig(policy_delay="soon")
    cfg = SystemConfig(loop=LoopConfig(method="vla"), policy_delay="0.10")
    system = build_system(cfg, lambda robot: PersonInput(ScriptedTeleop([])))
    try:
        assert isinstance(system.loop.policy, DelayedPolicy)
        assert str(system.loop.policy.delay) == "0.1"
        assert system.loop.policy.layout.horizon == 15  # the shipped policy's own layout
    finally:
        system.close()
