"""The loop with asynchronous execution (real-time chunking): on the MuJoCo table with the
closed-form Gaussian chunk policy, a simulated delay (deterministic) or a slow policy in the
planner thread (wall time, paced)."""

from __future__ import annotations

import threading
import time

import numpy as np
import torch

from assistron.assembly.realtime import RealtimeRunner
from assistron.core.interfaces import Mode
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from loop_helpers import ConstantDetector, GaussianChunkPolicy, frame, make_loop


def _env() -> SceneRecoveryEnv:
    return SceneRecoveryEnv(EnvConfig(image_size=224, lazy_images=True))  # render when read


def test_auto_with_a_simulated_delay_splices_chunks_and_never_waits_after_the_first():
    env = _env()
    try:
        policy = GaussianChunkPolicy(grip=0.0)
        loop = make_loop(
            env,
            [frame()] * 90,
            policy,
            ConstantDetector(0.1),
            method="vla",
            execution="async",
            simulated_delay="0.2",
        )
        recs = [loop.step() for _ in range(90)]
        stats = loop.async_stats
        assert stats.starved_ticks == 3  # only before the first chunk (0.2 s = 3 periods)
        assert stats.accepted >= 10 and set(stats.delays) == {3}
        assert sum(r.replanned for r in recs) == stats.accepted
        later = policy.requests[1:]
        assert all(r.prefix is not None and r.inference_delay == 3 for r in later)
        assert max(np.abs(r.executed[:7]).max() for r in recs) > 0  # the arm moved
        assert all(r.mode is Mode.AUTO for r in recs)
    finally:
        env.close()


def test_assist_places_the_persons_command_after_the_delay():
    env = _env()
    try:
        policy = GaussianChunkPolicy()
        frames = [frame(left=(0.0, 1.0))] * 40
        loop = make_loop(
            env, frames, policy, ConstantDetector(0.9), execution="async", simulated_delay="0.1"
        )
        recs = [loop.step() for _ in range(40)]
        assist = [r for r in policy.requests if r.guidance is not None]
        assert assist and all(r.guidance.start == r.inference_delay for r in assist)
        assert any(r.prefix is not None and r.inference_delay == 2 for r in assist)
        moved = [r for r in recs if r.mode is Mode.ASSIST and np.abs(r.executed[:7]).max() > 0]
        assert len(moved) > 20  # guided chunks executed while the person pushed
    finally:
        env.close()


def test_the_estop_drops_the_pending_chunk_and_a_failing_planner_holds_the_arm():
    env = _env()
    try:
        policy = GaussianChunkPolicy(grip=0.0)
        frames = [frame()] * 10 + [frame(pressed=("back",))] * 3 + [frame()] * 10
        loop = make_loop(
            env,
            frames,
            policy,
            ConstantDetector(0.1),
            method="vla",
            execution="async",
            simulated_delay="0.2",
        )
        recs = [loop.step() for _ in range(23)]
        assert loop.async_stats.invalidated >= 1
        stopped = [r for r in recs[10:] if r.mode is Mode.STOP]
        assert stopped and all(np.abs(r.executed[:7]).max() == 0 for r in stopped)
        bad = GaussianChunkPolicy(grip=0.0, nan=True)
        loop = make_loop(
            env,
            [frame()] * 8,
            bad,
            ConstantDetector(0.1),
            method="vla",
            execution="async",
            simulated_delay="0.1",
        )
        recs = [loop.step() for _ in range(8)]
        assert any("NaN" in e for r in recs for e in r.events)
        assert all(np.abs(r.executed[:7]).max() == 0 for r in recs)  # never a NaN action
    finally:
        env.close()


class SlowPolicy(GaussianChunkPolicy):
    """Plans take ``seconds`` of wall time (a GPU server behind a network, a big model)."""

    def __init__(self, seconds: float) -> None:
        super().__init__(grip=0.0)
        self.seconds = seconds
        self.threads: list[str] = []  # where each plan ran

    def plan(self, request):
        self.threads.append(threading.current_thread().name)
        time.sleep(self.seconds)
        return super().plan(request)


def test_a_slow_policy_in_the_planner_thread_never_stalls_the_paced_tick():
    """200 ms per chunk, paced at 15 Hz: no tick waits for a plan (a synchronous tick that
    planned would take >= 200 ms), chunks keep arriving, the measured delay is >= 3 periods.
    (Deadline-miss rates are measured by benchmarks/async.py, not asserted here.)"""
    torch.set_num_threads(1)
    env = _env()
    try:
        loop = make_loop(
            env,
            [frame()] * 75,
            SlowPolicy(0.2),
            ConstantDetector(0.1),
            method="vla",
            execution="async",
        )
        runner = RealtimeRunner(loop)
        runner.run(75)
        stats = loop.async_stats
        # no tick waited for the 200 ms plan: every plan ran on the planner thread, never on
        # the control thread (synchronous, each planning tick would take >= 200 ms); how long
        # the ticks took is the loaded machine's business (benchmarks/async.py measures it)
        policy = loop.policy
        assert policy.threads and set(policy.threads) == {"assistron-planner"}
        assert stats.accepted >= 5 and np.median(stats.delays) >= 3
        loop.close()
    finally:
        env.close()
