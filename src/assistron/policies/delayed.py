"""A policy whose plans take longer: the inference delay of a GPU server behind a network, a
bigger model, a loaded machine, added in wall time to any backend.

``assistron run --policy-delay 0.1`` (or ``lognormal:0.1,0.3``) lets a researcher see what
their deployment's latency does to the loop before they have the GPU: with synchronous execution
every re-plan stalls the tick; with asynchronous execution (real-time chunking) it should not.
The experiments simulate the delay in simulated time instead (``LoopConfig.simulated_delay``),
so their results do not depend on the machine; this wrapper is for wall-time runs and
``benchmarks/async.py``.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from assistron.control.execution import DelayModel
from assistron.core.interfaces import ChunkPolicy, ChunkRequest


class DelayedPolicy:
    """``policy`` with a delay drawn from ``delay`` (seeded) slept after each plan.

    Everything else (the layout, the normalizers, a remote client's ``close``) is the wrapped
    policy's own. Plans may come from the planner thread, so the draw is locked."""

    def __init__(self, policy: ChunkPolicy, delay: DelayModel | str, seed: int = 0) -> None:
        self.policy = policy
        self.delay = delay if isinstance(delay, DelayModel) else DelayModel.parse(delay)
        self.layout = policy.layout
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()

    def plan(self, request: ChunkRequest) -> np.ndarray:
        chunk = self.policy.plan(request)
        with self._lock:
            seconds = self.delay.draw(self._rng)
        time.sleep(seconds)
        return chunk

    def __getattr__(self, name: str) -> Any:
        if name == "policy":  # not set yet (unpickling, a failed __init__)
            raise AttributeError(name)
        return getattr(self.policy, name)

    def __repr__(self) -> str:
        return f"DelayedPolicy({self.policy!r}, delay={self.delay})"
