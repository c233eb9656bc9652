"""Asynchronous execution's bookkeeping (:mod:`assistron.control.execution`) as pure rules: requests
after the minimum execution horizon, the delay estimate, splicing at the step the robot has
reached, discarding stale and late chunks, invalidation on a mode or prompt change."""

from __future__ import annotations

import time

import numpy as np
import pytest

from assistron.control.execution import (
    AsyncChunks,
    AsyncConfig,
    DelayEstimator,
    DelayModel,
    SimulatedPlanner,
    ThreadPlanner,
    expected_joints,
)
from assistron.core.interfaces import ChunkRequest, Mode
from assistron.errors import ConfigError

DT = 1 / 15
Q = np.zeros(7)


class Recorder:
    """A plan function that returns chunk ``k`` filled with ``k`` (so the tests can tell which
    chunk executes) and keeps every request."""

    def __init__(self, horizon: int = 15) -> None:
        self.requests: list[ChunkRequest] = []
        self.horizon = horizon

    def submit(self, prefix, delay):
        request = ChunkRequest({}, "p", None, prefix=prefix, inference_delay=delay)
        return self.plan, request

    def plan(self, request):
        self.requests.append(request)
        k = len(self.requests)
        return np.full((self.horizon, 8), float(k)) * np.r_[np.full(7, 1e-3), 1.0]


def run(chunks: AsyncChunks, rec: Recorder, ticks: int, mode=Mode.AUTO, start: int = 0, q=Q):
    out = []
    for step in range(start, start + ticks):
        action, replanned = chunks.step(mode, "p", q, step, rec.submit)
        out.append((None if action is None else round(float(action[7])), replanned))
    return out


def test_delay_estimate_is_the_largest_recent_delay():
    est = DelayEstimator(window=3, initial=2)
    assert est.estimate() == 2
    for d in (1, 4, 2, 1, 1):
        est.observe(d)
    assert est.estimate() == 2 and est.observed == [2, 1, 1]  # the 4 left the window


def test_with_no_delay_a_chunk_is_requested_every_min_execution_steps():
    rec = Recorder()
    planner = SimulatedPlanner(DelayModel(0), DT)
    chunks = AsyncChunks(AsyncConfig(min_execution_steps=5), planner, DT)
    out = run(chunks, rec, 16)
    assert [a for a, _ in out] == [1] * 5 + [2] * 5 + [3] * 5 + [4]
    assert [r for _, r in out].count(True) == 4
    assert rec.requests[0].prefix is None  # the first chunk is fresh
    assert len(rec.requests[1].prefix) == 10 and rec.requests[1].inference_delay == 0


def test_a_delayed_chunk_is_spliced_at_the_step_the_robot_reached():
    """Delay 0.2 s = 3 periods: the first chunk arrives at tick 3 (ticks 0-2 hold: nothing to
    execute), is executed from its step 3; the next request carries the rest as the prefix and
    the estimated delay (the observed 3), and its chunk takes over 3 ticks later at step 3."""
    rec = Recorder()
    cfg = AsyncConfig(min_execution_steps=5, initial_delay=1)
    chunks = AsyncChunks(cfg, SimulatedPlanner(DelayModel(0.2), DT), DT)
    out = run(chunks, rec, 14)
    assert [a for a, _ in out[:3]] == [None] * 3 and chunks.stats.starved_ticks == 3
    assert [a for a, _ in out[3:]] == [1] * 8 + [2] * 3
    second = rec.requests[1]
    assert second.inference_delay == 3 and len(second.prefix) == 15 - 8  # the rest, from step 8
    assert chunks.stats.delays == [3, 3] and chunks.stats.accepted == 2


def test_a_mode_or_prompt_change_invalidates_the_executing_and_the_pending_chunk():
    rec = Recorder()
    chunks = AsyncChunks(AsyncConfig(), SimulatedPlanner(DelayModel(0.2), DT), DT)
    run(chunks, rec, 6)  # executing chunk 1, chunk 2 pending
    assert chunks.chunk is not None
    out = run(chunks, rec, 4, mode=Mode.ASSIST, start=6)
    assert out[0] == (None, False)  # nothing from AUTO executes in ASSIST
    assert chunks.stats.invalidated == 1
    assert all(r.prefix is None for r in rec.requests[2:])  # fresh in ASSIST


def test_a_chunk_for_a_state_the_robot_left_is_discarded():
    rec = Recorder()
    planner = SimulatedPlanner(DelayModel(0.2), DT)
    chunks = AsyncChunks(AsyncConfig(stale_tolerance=0.05), planner, DT)
    run(chunks, rec, 2)  # requested at q = 0
    out = run(chunks, rec, 2, start=2, q=np.full(7, 0.2))  # the arm was pushed 0.2 rad away
    assert chunks.stats.discarded_stale == 1 and out[-1][0] is None


def test_a_chunk_arriving_after_its_horizon_is_discarded():
    rec = Recorder(horizon=3)
    chunks = AsyncChunks(AsyncConfig(), SimulatedPlanner(DelayModel(0.4), DT), DT)  # 6 periods
    run(chunks, rec, 8)
    assert chunks.stats.discarded_late == 1 and chunks.chunk is None


def test_the_expected_joints_follow_the_frozen_prefix():
    from assistron.control.execution import Tag

    prefix = np.zeros((5, 8))
    prefix[:, 0] = 1.5  # rad/s on joint 1
    tag = Tag(0, Mode.AUTO, "p", 0, np.zeros(7), prefix)
    np.testing.assert_allclose(expected_joints(tag, 3, DT)[0], 3 * 1.5 * DT)
    still = Tag(0, Mode.AUTO, "p", 0, np.zeros(7), None)  # no prefix: the arm held still
    assert not expected_joints(still, 3, DT).any()


def test_the_thread_planner_never_blocks_and_drops_cancelled_plans():
    planner = ThreadPlanner()
    try:

        def slow(request):
            time.sleep(0.3)
            return np.ones((15, 8))

        start = time.perf_counter()
        planner.submit(slow, ChunkRequest({}, "p"), "a", 0)
        assert time.perf_counter() - start < 0.05 and planner.busy
        assert planner.poll(1) is None
        planner.cancel()  # a mode change while it computes
        time.sleep(0.5)
        assert planner.poll(2) is None and not planner.busy  # dropped, not delivered
        planner.submit(slow, ChunkRequest({}, "p"), "b", 3)
        time.sleep(0.5)
        result = planner.poll(4)
        assert result.tag == "b" and result.latency_s >= 0.3 and result.chunk.shape == (15, 8)
    finally:
        planner.close()


def test_delay_models_parse_and_draw_from_a_seed():
    assert DelayModel.parse("0.1") == DelayModel(0.1)
    model = DelayModel.parse("lognormal:0.1,0.3")
    draws = [model.draw(np.random.default_rng(7)) for _ in range(2)]
    assert draws[0] == draws[1] and draws[0] > 0
    for bad in ("fast", "lognormal:0.1", "-0.1"):
        with pytest.raises(ConfigError):
            DelayModel.parse(bad)


def test_the_planner_thread_can_run_below_the_control_thread():
    import os
    import threading

    from assistron.control.execution import ThreadPlanner

    def priority() -> int:
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    main = priority()
    planner = ThreadPlanner(nice=5)
    try:  # a plan reports the priority it ran at
        planner.submit(lambda request: np.array([priority()]), ChunkRequest({}, "p"), "a", 0)
        deadline = time.monotonic() + 10
        while (done := planner.poll(0)) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert done is not None and done.error is None
        assert int(done.chunk[0]) == min(19, main + 5)
        assert priority() == main  # the control thread is unchanged
    finally:
        planner.close()
    from assistron.control.execution import AsyncConfig

    assert AsyncConfig().planner_nice == 0  # the default: no starvation beside other work
    with pytest.raises(ConfigError, match="planner_nice"):
        AsyncConfig(planner_nice=20)
