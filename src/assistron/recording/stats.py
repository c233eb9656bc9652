"""Statistics of a recording: exact per-feature stats of numeric columns, image stats from
exact per-channel 256-bin histograms, as ``meta/stats.json`` and the episode rows store them."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from assistron.recording.schema import QUANTILES, _json_bytes


def _numeric_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """mean/std/min/max/count/quantiles over axis 0 of a (T, D) array."""
    x = x.astype(np.float64)
    out = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([x.shape[0]]),
    }
    qs = np.quantile(x, QUANTILES, axis=0)
    for q, v in zip(QUANTILES, qs, strict=True):
        out[f"q{round(q * 100):02d}"] = v
    return out


def _histogram_stats(hist: np.ndarray, num_frames: int) -> dict[str, np.ndarray]:
    """Per-channel stats from a (3, 256) pixel histogram, scaled to [0, 1], shape (3, 1, 1)."""
    hist = hist.astype(np.float64)
    values = np.arange(256, dtype=np.float64)
    n = hist.sum(axis=1)
    mean = (hist * values).sum(axis=1) / n
    var = (hist * (values - mean[:, None]) ** 2).sum(axis=1) / n
    cdf = np.cumsum(hist, axis=1)
    nz = hist > 0
    out = {
        "min": nz.argmax(axis=1).astype(np.float64),
        "max": 255.0 - nz[:, ::-1].argmax(axis=1),
        "mean": mean,
        "std": np.sqrt(var),
    }
    for q in QUANTILES:  # inverted CDF: smallest value with cdf >= q * n
        out[f"q{round(q * 100):02d}"] = (cdf >= (q * n)[:, None]).argmax(axis=1).astype(float)
    res = {k: (v / 255.0).reshape(3, 1, 1) for k, v in out.items()}
    res["count"] = np.array([num_frames])
    return res


def _jsonable(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
    return {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in stats.items()}


def _row_stat(stat: str, value: np.ndarray) -> list[Any]:
    """An episode-row stats cell as upstream stores it: nested lists, ``count`` as int64."""
    if stat == "count":
        return [int(v) for v in np.asarray(value).ravel()]
    return np.asarray(value, dtype=np.float64).tolist()


def dataset_stats_bytes(
    keys: Iterable[str],
    history: Mapping[str, list[np.ndarray]],
    hist: Mapping[str, np.ndarray],
    total: int,
) -> bytes:
    """``meta/stats.json``: for each of ``keys`` (in order), the stats of its numeric column
    over every frame (``history``: one array per episode) or of its image histogram
    (``hist``, over ``total`` frames)."""
    stats: dict[str, dict[str, np.ndarray]] = {}
    for k in keys:
        if k in history:
            x = np.concatenate(history[k])
            stats[k] = _numeric_stats(x.reshape(len(x), -1))
        elif k in hist:
            stats[k] = _histogram_stats(hist[k], total)
    return _json_bytes(_jsonable(stats))
