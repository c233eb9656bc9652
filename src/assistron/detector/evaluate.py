"""Evaluation of interaction detectors: accuracy and average precision, per detector (close /
open) and overall (paper Tab. "interaction_metrics"), and a ``p_it`` plot along an episode."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from assistron.detector.data import WristFrameDataset, validate_episode
from assistron.detector.labels import CLOSE, LabelConfig, label_episode
from assistron.detector.model import InteractionDetector
from assistron.errors import DataError


def average_precision(
    y_true: np.ndarray | Sequence[int], scores: np.ndarray | Sequence[float]
) -> float:
    """Average precision as in ``sklearn.metrics.average_precision_score`` (binary):
    ``AP = sum_n (R_n - R_{n-1}) P_n`` over the distinct score thresholds in decreasing order
    (step-wise, no interpolation); tied scores form one threshold."""
    y = np.asarray(y_true).astype(bool).reshape(-1)
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if y.shape != s.shape:
        raise ValueError(f"y_true and scores differ in length: {y.shape} vs {s.shape}")
    if y.size == 0:
        raise DataError("average precision of an empty set: evaluate on at least one frame")
    if not np.all(np.isfinite(s)):
        raise ValueError("scores contain NaN/Inf")
    n_pos = int(y.sum())
    if n_pos == 0:
        raise DataError(
            "average precision is undefined without positive frames: evaluate on episodes "
            "that contain gripper changes"
        )
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), s.size - 1]  # last index of each distinct score
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    precision = tp / (tp + fp)
    recall = tp / n_pos
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def binary_metrics(y_true: np.ndarray, p: np.ndarray, threshold: float = 0.5) -> dict[str, Any]:
    """Accuracy at ``threshold`` and AP (``None`` when the set has no positives)."""
    y = np.asarray(y_true).astype(bool)
    p = np.asarray(p, dtype=np.float64)
    if y.size == 0:
        return {"n": 0, "positives": 0, "accuracy": None, "ap": None}
    pred = p > threshold
    n_pos = int(y.sum())
    return {
        "n": int(y.size),
        "positives": n_pos,
        "accuracy": float(np.mean(pred == y)),
        "ap": average_precision(y, p) if n_pos > 0 else None,
        "precision": float(np.mean(y[pred])) if pred.any() else None,
        "recall": float(np.mean(pred[y])) if n_pos else None,
    }


@torch.no_grad()
def predict_dataset(
    detector: InteractionDetector, dataset: WristFrameDataset, batch_size: int = 128
) -> np.ndarray:
    """``p_it`` for every frame of the dataset, routed by each frame's gripper state."""
    out = np.empty(len(dataset), dtype=np.float32)
    g = dataset.gripper_open.numpy()
    for state in (True, False):
        idx = np.flatnonzero(g == state)
        net = detector.net_for(state)
        for i in range(0, idx.size, batch_size):
            j = idx[i : i + batch_size]
            out[j] = net.p_it(dataset.images[torch.as_tensor(j)]).numpy()
    return out


def evaluate_detector(
    detector: InteractionDetector,
    episodes: Sequence[Mapping[str, Any]],
    threshold: float = 0.5,
    label_config: LabelConfig | None = None,
    dataset: WristFrameDataset | None = None,
) -> dict[str, Any]:
    """Accuracy / AP overall and per detector: ``close`` = frames with the gripper open,
    ``open`` = frames with it closed (for a unified detector the same split of its frames)."""
    ds = dataset or WristFrameDataset(
        episodes, detector.config.image_size, "all", label_config=label_config
    )
    ds.require_positives()
    p = predict_dataset(detector, ds)
    y = ds.labels.numpy()
    g = ds.gripper_open.numpy()
    return {
        "overall": binary_metrics(y, p, threshold),
        "close": binary_metrics(y[g], p[g], threshold),
        "open": binary_metrics(y[~g], p[~g], threshold),
        "counts": ds.counts(),
    }


def plot_episode(
    detector: InteractionDetector,
    episode: Mapping[str, Any],
    path: str | Path,
    threshold: float = 0.5,
    title: str = "",
) -> Path:
    """PNG of ``p_it`` along one episode, with labels shaded and gripper changes marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = validate_episode(episode)
    lab = label_episode(ep["gripper"], ep["fps"])
    p = np.asarray(detector.predict(ep["wrist"], lab.gripper_open), dtype=np.float64)
    t = np.arange(p.size) / ep["fps"]
    fig, ax = plt.subplots(figsize=(11, 3.2))
    ax.fill_between(
        t,
        0,
        1,
        where=lab.positive,
        step="post",
        color="tab:orange",
        alpha=0.2,
        label="label: interaction (2 s before change)",
    )
    ax.plot(t, p, color="tab:blue", lw=1.4, label="$p_{it}$")
    ax.plot(t, ep["gripper"], color="grey", lw=1.0, ls=":", label="gripper (1 = closed)")
    ax.axhline(threshold, color="k", lw=0.8, ls="--", label=r"$\tau_{it}$")
    for c, kind in lab.changes:
        ax.axvline(c / ep["fps"], color="tab:red" if kind == CLOSE else "tab:green", lw=1.2)
    ax.plot([], [], color="tab:red", label="grasp (close)")
    ax.plot([], [], color="tab:green", label="release (open)")
    ax.set_xlabel("time [s]")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title or f"interaction confidence ({detector.config.variant} detector)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """The paper's table layout: accuracy and AP in %, with close/open for dual variants."""

    def pct(v: float | None) -> str:
        return "  n/a" if v is None else f"{100 * v:5.1f}"

    rows = [f"{'Method':<22} | {'Test Acc. (%)':<28} | {'Test AP (%)':<28}"]
    for name, r in results.items():
        acc = (
            f"{pct(r['overall']['accuracy'])} (Close {pct(r['close']['accuracy'])}, "
            f"Open {pct(r['open']['accuracy'])})"
        )
        ap = (
            f"{pct(r['overall']['ap'])} (Close {pct(r['close']['ap'])}, "
            f"Open {pct(r['open']['ap'])})"
        )
        rows.append(f"{name:<22} | {acc:<28} | {ap:<28}")
    return "\n".join(rows)
