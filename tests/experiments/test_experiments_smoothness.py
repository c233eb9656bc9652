"""Tests of assistron.experiments.smoothness (Appendix, Table tab:smoothness)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from assistron.experiments import smoothness as sm


def _tiny() -> list[np.ndarray]:
    c0 = np.zeros((3, 7))
    c0[:, 0] = [1.0, 2.0, 4.0]
    c1 = np.zeros((3, 7))
    c1[:, 0], c1[:, 1] = 3.0, 4.0  # constant (3, 4): |a| = 5
    return [c0, c1]


def test_hand_computed_values():
    m = sm.chunk_metrics(_tiny(), dt=1.0)
    np.testing.assert_allclose(m.vel_rms, [math.sqrt((1 + 4 + 16) / 3), 5.0])
    np.testing.assert_allclose(m.acc_rms, [math.sqrt((1 + 4) / 2), 0.0])
    np.testing.assert_allclose(m.jerk_rms, [1.0, 0.0])
    np.testing.assert_allclose(m.jump, [math.sqrt(1 + 16)])  # (3,4) - (4,0)


def test_dt_scaling_default_15hz():
    m = sm.chunk_metrics(_tiny())
    np.testing.assert_allclose(m.acc_rms[0], 15 * math.sqrt(2.5))
    np.testing.assert_allclose(m.jerk_rms[0], 225.0)
    np.testing.assert_allclose(m.vel_rms[0], math.sqrt(7))


def test_jump_definitions():
    chunks = _tiny()
    # boundary, chunk k executed for 1 step: (3,4) - (1,0)
    assert sm.chunk_metrics(chunks, n_exec=1).jump[0] == pytest.approx(math.sqrt(4 + 16))
    # same_time, n_exec=1: chunk k had (2,0) scheduled for the tick chunk k+1 starts
    assert sm.chunk_metrics(chunks, n_exec=1, jump="same_time").jump[0] == pytest.approx(
        math.sqrt(1 + 16)
    )
    assert sm.chunk_metrics(chunks, n_exec=2, jump="same_time").jump[0] == pytest.approx(
        math.sqrt(1 + 16)
    )
    with pytest.raises(ValueError, match="n_exec < H"):
        sm.chunk_metrics(chunks, jump="same_time")
    with pytest.raises(ValueError, match="unknown jump"):
        sm.chunk_metrics(chunks, jump="mean")  # type: ignore[arg-type]


def test_episodes_and_gripper_column():
    chunks = [np.hstack([c, np.full((3, 1), 9.0)]) for c in _tiny() * 2]  # 8 dims
    m = sm.chunk_metrics(chunks, episode=[0, 0, 1, 1])
    assert m.vel_rms.size == 4 and m.jump.size == 2  # no jump across the episode boundary
    np.testing.assert_allclose(m.vel_rms[1], 5.0)  # gripper column ignored


@pytest.mark.parametrize(
    "chunks, match",
    [
        ([np.zeros((2, 7))], "H >= 3"),
        ([np.zeros((3, 6))], "fewer than n_joints"),
        ([np.full((3, 7), np.nan)], "NaN"),
        ([np.zeros((3, 7)), np.zeros((4, 7))], "share one shape"),
        ([], "no chunks"),
    ],
)
def test_errors(chunks, match):
    with pytest.raises(ValueError, match=match):
        sm.chunk_metrics(chunks)


def _sinusoid_chunks(n: int, h: int = 15, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(n * h) / 15.0
    phase = np.linspace(0, np.pi, 7)
    a = 0.5 * np.sin(2 * np.pi * 0.3 * t[:, None] + phase)
    a = a + noise * rng.normal(size=a.shape)
    return list(a.reshape(n, h, 7))


def test_noisy_vs_smooth_table():
    noisy, smooth = _sinusoid_chunks(200, noise=0.1, seed=1), _sinusoid_chunks(200)
    tab = sm.smoothness_table(noisy, smooth, names=("Noisy", "Smooth"))
    rows = {r.key: r for r in tab.rows}
    assert list(rows) == ["vel_rms", "acc_rms", "jerk_rms", "jump"]
    for key in ("acc_rms", "jerk_rms", "jump"):
        assert rows[key].median_a > rows[key].median_b
        assert rows[key].ratio > 1.0
        assert rows[key].pvalue < 1e-30
    assert rows["jerk_rms"].ratio > rows["acc_rms"].ratio > 1  # noise amplified by derivatives
    assert rows["vel_rms"].ratio > 1.0
    # p-values are exactly scipy's two-sided MWU on the per-chunk values
    ma, mb = sm.chunk_metrics(noisy), sm.chunk_metrics(smooth)
    ref = sps.mannwhitneyu(ma.acc_rms, mb.acc_rms, alternative="two-sided")
    assert rows["acc_rms"].pvalue == pytest.approx(ref.pvalue)
    assert rows["acc_rms"].u_statistic == pytest.approx(ref.statistic)
    assert (rows["vel_rms"].n_a, rows["jump"].n_a) == (200, 199)
    assert "| Metric | Noisy | Smooth | Ratio | p-value |" in tab.markdown
    assert "Jerk RMS (rad/s^3)" in tab.markdown and "×10^" in tab.markdown


def test_boundary_jumps_are_measured_at_new_chunks_within_one_mode():
    from assistron.experiments.smoothness import boundary_jumps

    u = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 3.0], [0.0, 4.0]]
    new = [True, False, True, False, True, True]
    mode = ["auto", "auto", "auto", "auto", "auto", "assist"]
    # tick 2: |(1,0)-(1,0)| = 0; tick 4: |(0,3)-(0,0)| = 3; tick 5 changed mode: not a boundary
    np.testing.assert_allclose(boundary_jumps(u, new, mode), [0.0, 3.0])
    assert boundary_jumps([], [], []).shape == (0,)
