"""Synthetic wrist-camera episodes for tests and smoke runs (not a substitute for recordings).

Each episode alternates open / closed gripper segments. Before every gripper change a coloured
blob grows in the image (red before a grasp, blue before a release: the two detectors see
different visual patterns, as in the paper's asymmetry), a grey bar at the bottom shows closed
fingers, and some segments contain a near-miss (the blob grows and recedes without a change) so
that negatives include look-alikes. The episode dict follows :mod:`assistron.detector.data`'s
protocol: ``wrist`` (T, H, W, 3) uint8, ``gripper`` (T,) float in [0, 1], ``fps``.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from assistron.detector.labels import label_episode


def synthetic_gripper(
    rng: np.random.Generator, num_frames: int, fps: float, segment_s: tuple[float, float]
) -> np.ndarray:
    """Alternating open/closed gripper positions with a short ramp at each change."""
    g = np.zeros(num_frames, dtype=np.float64)
    t, closed = 0, False
    ramp = max(2, round(0.25 * fps))
    while t < num_frames:
        seg = max(ramp + 1, round(rng.uniform(*segment_s) * fps))
        g[t : t + seg] = 1.0 if closed else 0.0
        if t > 0:  # ramp from the previous value
            r = np.linspace(0.0, 1.0, ramp + 2)[1:-1][: num_frames - t]
            g[t : t + r.size] = r if closed else 1.0 - r
        t += seg
        closed = not closed
    g = g[:num_frames] + rng.normal(0.0, 0.02, num_frames)
    return np.clip(g, 0.0, 1.0)


def make_synthetic_episode(
    seed: int,
    num_frames: int = 150,
    fps: float = 15.0,
    size: int = 64,
    segment_s: tuple[float, float] = (2.5, 5.0),
    lead_s: float = 3.0,
    near_miss_prob: float = 0.5,
    noise: float = 6.0,
) -> dict[str, Any]:
    """One synthetic episode; the blob radius grows over the last ``lead_s`` seconds before a
    gripper change (so frames 2..3 s before a change are harder negatives)."""
    rng = np.random.default_rng(seed)
    gripper = synthetic_gripper(rng, num_frames, fps, segment_s)
    labels = label_episode(gripper, fps)
    # time to the next change (frames), inf after the last change
    ttc = np.full(num_frames, np.inf)
    prev = 0
    for c, _ in labels.changes:
        ttc[prev:c] = c - np.arange(prev, c)
        prev = c
    prox = np.clip(1.0 - ttc / (lead_s * fps), 0.0, 1.0)
    # near misses: a bump of proximity that does not end in a change
    bounds = [0, *[c for c, _ in labels.changes], num_frames]
    for a, b in itertools.pairwise(bounds):
        span = b - a - round(lead_s * fps) - 4
        if span > 10 and rng.random() < near_miss_prob:
            width = min(span, round(rng.uniform(1.0, 2.0) * fps))
            start = a + int(rng.integers(0, span - width + 1))
            bump = rng.uniform(0.3, 0.6) * np.sin(np.linspace(0, np.pi, width))
            prox[start : start + width] = np.maximum(prox[start : start + width], bump)

    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    base = rng.uniform(60, 160, 3).astype(np.float32)
    tex = rng.normal(0, 1, (size // 8 + 1, size // 8 + 1, 3)).astype(np.float32)
    tex = np.kron(tex, np.ones((8, 8, 1), np.float32))[:size, :size] * 12.0
    bg = np.clip(base + tex, 0, 255)
    frames = np.empty((num_frames, size, size, 3), dtype=np.uint8)
    centre = rng.uniform(0.35, 0.65, 2) * size
    rmax = 0.33 * size
    for t in range(num_frames):
        centre = np.clip(centre + rng.normal(0, 0.01 * size, 2), 0.25 * size, 0.75 * size)
        img = bg.copy()
        r = rmax * prox[t]
        if r > 0.5:
            mask = (yy - centre[0]) ** 2 + (xx - centre[1]) ** 2 < r * r
            colour = (210.0, 40.0, 40.0) if labels.gripper_open[t] else (40.0, 60.0, 210.0)
            img[mask] = colour
        if not labels.gripper_open[t]:
            img[int(0.88 * size) :, int(0.3 * size) : int(0.7 * size)] = 90.0
        img += rng.normal(0, noise, img.shape).astype(np.float32)
        frames[t] = np.clip(img, 0, 255).astype(np.uint8)
    return {"wrist": frames, "gripper": gripper.astype(np.float32), "fps": float(fps)}


def make_synthetic_episodes(n: int, seed: int = 0, **kwargs: Any) -> list[dict[str, Any]]:
    """``n`` synthetic episodes with seeds ``seed .. seed + n - 1``."""
    return [make_synthetic_episode(seed + i, **kwargs) for i in range(n)]
