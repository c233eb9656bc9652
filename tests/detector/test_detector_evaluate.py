"""Average precision (sklearn's step-wise definition) and the evaluation report."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.detector.evaluate import average_precision, binary_metrics


def brute_force_ap(y: np.ndarray, s: np.ndarray) -> float:
    """sum_n (R_n - R_{n-1}) P_n with one threshold per distinct score, written naively."""
    ap, prev_r = 0.0, 0.0
    for thr in sorted(set(s.tolist()), reverse=True):
        pred = s >= thr
        p = (y & pred).sum() / pred.sum()
        r = (y & pred).sum() / y.sum()
        ap += (r - prev_r) * p
        prev_r = r
    return float(ap)


def test_ap_hand_example() -> None:
    # sklearn docs example: average_precision_score([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.8]) = 0.8333
    # ranked: 0.8 (+) P=1 R=.5 | 0.4 (-) P=.5 R=.5 | 0.35 (+) P=2/3 R=1 | 0.1 (-)
    # AP = 0.5 * 1 + 0.5 * 2/3 = 5/6
    assert average_precision([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.8]) == pytest.approx(5 / 6)


def test_ap_ties_form_one_threshold() -> None:
    # threshold 0.5: tp=1 fp=1 (P=.5, R=.5); threshold 0.2: P=2/3, R=1 -> .25 + 1/3
    assert average_precision([1, 0, 1], [0.5, 0.5, 0.2]) == pytest.approx(0.25 + 1 / 3)
    assert average_precision([1, 1, 0, 0], [0.9, 0.8, 0.2, 0.1]) == pytest.approx(1.0)
    assert average_precision([0, 1], [0.7, 0.7]) == pytest.approx(0.5)


def test_ap_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = rng.random(40) < 0.3
        y[0] = True
        s = rng.integers(0, 8, 40) / 8.0  # many ties
        assert average_precision(y, s) == pytest.approx(brute_force_ap(y, s))


def test_ap_bad_input() -> None:
    with pytest.raises(ValueError, match="positive"):
        average_precision([0, 0], [0.1, 0.2])
    with pytest.raises(ValueError, match="empty"):
        average_precision([], [])
    with pytest.raises(ValueError, match="length"):
        average_precision([0, 1], [0.1])


def test_binary_metrics() -> None:
    m = binary_metrics(np.array([1, 0, 1, 0]), np.array([0.9, 0.6, 0.4, 0.1]))
    assert m["accuracy"] == pytest.approx(0.5) and m["n"] == 4 and m["positives"] == 2
    assert m["precision"] == pytest.approx(0.5) and m["recall"] == pytest.approx(0.5)
    assert binary_metrics(np.array([0, 0]), np.array([0.1, 0.2]))["ap"] is None
