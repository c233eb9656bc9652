"""Automatic interaction labels from gripper-state changes (paper Sec. 3, Appendix "Implementation
Details of Interaction Detector").

Frames within a 2 s window *before* a gripper-state change (open -> closed: a grasp, closed ->
open: a release) are positive interaction samples; all other frames are negative. The window is
counted in frames at each episode's own rate (2 s at 15 fps = 30 frames) and clipped at the
previous change: a frame is positive when the *next* change after it happens within the window.
Conventions (DROID): ``gripper`` is the gripper position in [0, 1], 0 = open, 1 = closed; the
binary state uses a threshold of 0.5 with hysteresis. Why the hysteresis and the clipping:
``docs/decisions.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from assistron.errors import DataError

# values of EpisodeLabels.anticipates
NONE, CLOSE, OPEN = 0, 1, 2
TRANSITION_NAMES: dict[int, str] = {NONE: "none", CLOSE: "close", OPEN: "open"}


@dataclass(frozen=True)
class LabelConfig:
    """Labelling parameters (paper: 2 s window before a gripper-state change)."""

    window_s: float = 2.0
    threshold: float = 0.5
    hysteresis: float = 0.1  # closed above threshold + h/2, open below threshold - h/2

    def __post_init__(self) -> None:
        if self.window_s <= 0:
            raise DataError(f"window_s must be > 0 seconds; got {self.window_s}")
        if not 0.0 < self.threshold < 1.0:
            raise DataError(f"threshold must lie in (0, 1); got {self.threshold}")
        if not 0.0 <= self.hysteresis < 2 * min(self.threshold, 1 - self.threshold):
            raise DataError(
                f"hysteresis must lie in [0, {2 * min(self.threshold, 1 - self.threshold)}); "
                f"got {self.hysteresis}"
            )


@dataclass(frozen=True)
class EpisodeLabels:
    """Per-frame labels of one episode.

    ``positive[t]``: frame t lies within the window before a gripper change.
    ``anticipates[t]``: which change a positive frame anticipates (CLOSE / OPEN), NONE otherwise.
    ``gripper_open[t]``: binary gripper state at frame t (routing of the dual detectors).
    ``changes``: (frame index of the first frame in the new state, CLOSE or OPEN), in order.
    """

    positive: np.ndarray
    anticipates: np.ndarray
    gripper_open: np.ndarray
    window_frames: int
    changes: list[tuple[int, int]] = field(default_factory=list)

    @property
    def num_positive(self) -> int:
        return int(self.positive.sum())

    @property
    def num_negative(self) -> int:
        return int(self.positive.size - self.positive.sum())


def window_frames(fps: float, window_s: float = 2.0) -> int:
    """Number of frames in a window of ``window_s`` seconds at ``fps`` (15 fps, 2 s -> 30)."""
    if not np.isfinite(fps) or fps <= 0:
        raise DataError(f"fps must be a positive number; got {fps!r} (set the episode's fps)")
    return max(1, round(window_s * fps))


def gripper_states(gripper: np.ndarray, config: LabelConfig | None = None) -> np.ndarray:
    """Binary open state per frame from gripper positions, with hysteresis (True = open)."""
    cfg = config or LabelConfig()
    g = np.asarray(gripper, dtype=np.float64)
    if g.ndim != 1:
        raise DataError(f"gripper must be a 1-D array of positions (T,); got shape {g.shape}")
    if g.size == 0:
        raise DataError("gripper is empty: an episode needs at least one frame")
    if not np.all(np.isfinite(g)):
        raise DataError("gripper contains NaN/Inf: clean the recording before labelling")
    hi = cfg.threshold + cfg.hysteresis / 2
    lo = cfg.threshold - cfg.hysteresis / 2
    out = np.empty(g.size, dtype=bool)
    is_open = bool(g[0] < cfg.threshold)
    for t, v in enumerate(g):
        if is_open and v > hi:
            is_open = False
        elif not is_open and v < lo:
            is_open = True
        out[t] = is_open
    return out


def label_episode(
    gripper: np.ndarray, fps: float, config: LabelConfig | None = None
) -> EpisodeLabels:
    """Label every frame of an episode from its gripper positions (paper: 2 s before a change)."""
    cfg = config or LabelConfig()
    is_open = gripper_states(gripper, cfg)
    n = window_frames(fps, cfg.window_s)
    positive = np.zeros(is_open.size, dtype=bool)
    anticipates = np.full(is_open.size, NONE, dtype=np.int8)
    change_idx = np.flatnonzero(is_open[1:] != is_open[:-1]) + 1
    changes: list[tuple[int, int]] = []
    prev = 0
    for c in change_idx:
        kind = CLOSE if is_open[c - 1] else OPEN
        start = max(prev, c - n)
        positive[start:c] = True
        anticipates[start:c] = kind
        changes.append((int(c), kind))
        prev = int(c)
    return EpisodeLabels(positive, anticipates, is_open, n, changes)


def split_episodes(
    episode_ids: int | Sequence[int],
    test_fraction: float = 0.2,
    seed: int = 0,
    groups: Sequence[object] | None = None,
) -> tuple[list[int], list[int]]:
    """Seeded train/test split *by episode* (never by frame, so neighbouring near-identical
    frames cannot leak between the sets). With ``groups`` (one key per episode, e.g. the scene
    seed) whole groups go to one side. Returns (train_ids, test_ids), each sorted."""
    ids = (
        list(range(episode_ids)) if isinstance(episode_ids, int) else [int(i) for i in episode_ids]
    )
    if len(set(ids)) != len(ids):
        raise DataError("episode ids must be unique")
    if not 0.0 < test_fraction < 1.0:
        raise DataError(f"test_fraction must lie in (0, 1); got {test_fraction}")
    if len(ids) < 2:
        raise DataError(
            f"need at least 2 episodes to split by episode; got {len(ids)} (record more episodes)"
        )
    keys = list(ids) if groups is None else list(groups)
    if len(keys) != len(ids):
        raise DataError(f"groups must have one entry per episode ({len(ids)}); got {len(keys)}")
    uniq = sorted(set(keys), key=str)
    if len(uniq) < 2:
        raise DataError("all episodes are in one group: cannot split by group")
    rng = np.random.default_rng(seed)
    perm = [uniq[i] for i in rng.permutation(len(uniq))]
    n_test = min(len(uniq) - 1, max(1, round(test_fraction * len(uniq))))
    test_keys = set(perm[:n_test])
    test = [i for i, k in zip(ids, keys, strict=True) if k in test_keys]
    train = [i for i, k in zip(ids, keys, strict=True) if k not in test_keys]
    return sorted(train), sorted(test)
