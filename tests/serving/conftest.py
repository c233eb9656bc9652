"""Shared fixtures: the shipped embedded policy, one `assistron serve` on a free loopback port,
and DROID observations (openpi's keys) with their Assistron twins."""

from __future__ import annotations

import functools
import socket

import numpy as np
import pytest
import torch

from assistron.core.interfaces import ChunkRequest
from assistron.policies.registry import make_policy
from assistron.policies.remote.client import wait_healthy
from assistron.serving.server import PolicyServer, ServeConfig, ServerThread

torch.set_num_threads(1)

PROMPT = "open the drawer"


@pytest.fixture(scope="session")
def policy():
    """The shipped embedded checkpoint, as `assistron serve --policy embedded` loads it."""
    return make_policy("embedded")


@pytest.fixture(scope="session")
def server(policy):
    """One server for the session, on a free port (port=0)."""
    srv = PolicyServer(policy, ServeConfig(port=0), spec="embedded")
    srv.warmup()
    with ServerThread(srv) as thread:
        yield thread


class Obs:
    """Random camera frames and joints: ``droid`` (openpi's request keys) and ``assistron``
    (the same values under the keys ``policy.plan`` reads)."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.assistron = {
            "exterior_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
            "wrist_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
            "joint_position": rng.normal(0.0, 0.5, 7),
            "gripper_position": np.array([rng.uniform()]),
        }
        a = self.assistron
        self.droid = {
            "observation/exterior_image_1_left": a["exterior_image"],
            "observation/wrist_image_left": a["wrist_image"],
            "observation/joint_position": a["joint_position"],
            "observation/gripper_position": a["gripper_position"],
            "prompt": PROMPT,
        }


@pytest.fixture
def obs():
    return Obs(0)


def noise(seed: int) -> torch.Tensor:
    return torch.randn((15, 32), generator=torch.Generator().manual_seed(seed))


def local_plan(policy, obs: Obs, seed: int, guidance=None, num_steps: int = 10) -> np.ndarray:
    """In-process ``policy.plan`` from the noise of ``seed``."""
    return policy.plan(ChunkRequest(obs.assistron, PROMPT, guidance, num_steps, noise(seed)))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def helpers():
    """The module-level helpers, for test files (pytest's importlib mode: no conftest import)."""

    class H:
        Obs = Obs
        noise = staticmethod(noise)
        local_plan = staticmethod(local_plan)
        free_port = staticmethod(free_port)
        wait_healthy = staticmethod(functools.partial(wait_healthy, poll_s=0.1))
        PROMPT = PROMPT

    return H
