"""`assistron serve` with a LeRobot pi0.5 (tiny, random, offline): the 50 x 32 layout travels in
the metadata and remote chunks equal in-process ones, guided or not."""

from __future__ import annotations

import numpy as np
import torch

from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.policies.remote.client import RemotePolicy
from assistron.serving.server import PolicyServer, ServeConfig, ServerThread


def test_served_lerobot_pi05_gives_its_own_chunks():
    from assistron.testing.lerobot import tiny_pi05

    policy = tiny_pi05(image_size=32)
    rng = np.random.default_rng(0)
    obs = {
        "exterior_image": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
        "joint_position": rng.normal(size=7),
        "gripper_position": np.array([0.2]),
    }
    with ServerThread(PolicyServer(policy, ServeConfig(port=0, image_size=32), "tiny")) as st:
        remote = RemotePolicy(st.url, timeout_s=30)
        assert remote.layout == policy.layout and remote.layout.horizon == 50
        chunks = []
        for guidance in (None, Guidance(np.full(7, 0.3))):

            def req(guidance=guidance):
                gen = torch.Generator().manual_seed(1)
                return ChunkRequest(obs, "open the drawer", guidance, 5, generator=gen)

            chunks.append(remote.plan(req()))
            assert chunks[-1].shape == (50, 8)
            np.testing.assert_array_equal(chunks[-1], policy.plan(req()))
        assert not np.array_equal(chunks[0], chunks[1])  # the guidance reached the policy
        remote.close()
