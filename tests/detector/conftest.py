"""Shared fixtures for the detector tests: small synthetic episodes (32 x 32 frames)."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from assistron.testing.detector import make_synthetic_episodes


@pytest.fixture(autouse=True)
def _few_threads() -> None:
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_episodes() -> list[dict[str, Any]]:
    return make_synthetic_episodes(6, seed=0, size=32, num_frames=120)
