"""Smoothness of action chunks (paper Appendix "Discussion on Diffusion Assistance", Table
tab:smoothness).

Each chunk is an ``(H, D)`` array of joint velocities (rad/s) at 15 Hz (``dt = 1/15`` s); only the
first ``n_joints=7`` columns are used (DROID chunks carry the gripper in column 8). Per chunk:
velocity RMS ``sqrt(mean_t ||a_t||^2)`` (rad/s), acceleration RMS of ``(a_{t+1} - a_t)/dt``
(rad/s^2) and jerk RMS of ``(a_{t+2} - 2a_{t+1} + a_t)/dt^2`` (rad/s^3). Inter-chunk jump (rad/s),
per pair of consecutive chunks of an episode: ``jump="boundary"`` (default)
``||c_{k+1}[0] - c_k[n_exec - 1]||_2`` (``n_exec=None``: ``c_k[-1]``), ``jump="same_time"``
``||c_{k+1}[0] - c_k[n_exec]||_2`` (needs ``n_exec < H``). :func:`smoothness_table` compares two
methods: medians, ``median_a / median_b`` and a two-sided Mann-Whitney U per metric
(``scipy.stats.mannwhitneyu``). Why these jump definitions: ``docs/decisions.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as sps

from assistron.core.action_space import ARM_DOF
from assistron.errors import ConfigError

CONTROL_HZ = 15.0
JUMPS: tuple[str, ...] = ("boundary", "same_time")
METRICS: tuple[tuple[str, str, str], ...] = (
    ("vel_rms", "Vel. magnitude RMS", "rad/s"),
    ("acc_rms", "Acceleration RMS", "rad/s^2"),
    ("jerk_rms", "Jerk RMS", "rad/s^3"),
    ("jump", "Inter-chunk jump", "rad/s"),
)


@dataclass(frozen=True)
class ChunkMetrics:
    """Per-chunk RMS metrics (length N) and inter-chunk jumps (one per consecutive pair)."""

    vel_rms: NDArray[np.float64]
    acc_rms: NDArray[np.float64]
    jerk_rms: NDArray[np.float64]
    jump: NDArray[np.float64]


@dataclass(frozen=True)
class MetricRow:
    """One row of the smoothness table."""

    key: str
    metric: str
    unit: str
    median_a: float
    median_b: float
    ratio: float
    u_statistic: float
    pvalue: float
    n_a: int
    n_b: int


@dataclass(frozen=True)
class SmoothnessTable:
    """Rows in the paper's order plus a markdown rendering."""

    names: tuple[str, str]
    rows: tuple[MetricRow, ...]
    markdown: str


def _stack(chunks: Sequence[ArrayLike] | ArrayLike, n_joints: int) -> NDArray[np.float64]:
    arrs = [np.asarray(c, dtype=float) for c in chunks]  # type: ignore[union-attr]
    if not arrs:
        raise ValueError("no chunks given")
    for i, a in enumerate(arrs):
        if a.ndim != 2:
            raise ValueError(f"chunk {i}: expected shape (H, D), got {a.shape}")
        if a.shape[1] < n_joints:
            raise ValueError(f"chunk {i}: has {a.shape[1]} dims, fewer than n_joints={n_joints}")
        if a.shape[0] < 3:
            raise ValueError(f"chunk {i}: needs H >= 3 steps for the jerk, got {a.shape[0]}")
        if not np.isfinite(a).all():
            raise ValueError(f"chunk {i}: contains NaN/Inf")
    if len({a.shape for a in arrs}) != 1:
        raise ValueError(f"chunks must share one shape, got {sorted({a.shape for a in arrs})}")
    return np.stack(arrs)[:, :, :n_joints]


def _rms_norm(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """RMS over steps (axis 1) of the l2 norm over joints (axis 2)."""
    return np.sqrt(np.mean(np.sum(x * x, axis=2), axis=1))


def chunk_metrics(
    chunks: Sequence[ArrayLike] | ArrayLike,
    dt: float = 1.0 / CONTROL_HZ,
    n_exec: int | None = None,
    jump: Literal["boundary", "same_time"] = "boundary",
    episode: Sequence[object] | None = None,
    n_joints: int = ARM_DOF,
) -> ChunkMetrics:
    """Velocity/acceleration/jerk RMS per chunk and inter-chunk jumps (Appendix, smoothness).

    ``chunks`` in execution order; ``episode`` (one id per chunk) stops jumps across episodes.
    """
    if jump not in JUMPS:
        raise ConfigError(f"unknown jump definition {jump!r}; choose one of {list(JUMPS)}")
    if not dt > 0:
        raise ConfigError(f"dt must be > 0, got {dt}")
    a = _stack(chunks, n_joints)
    n, h = a.shape[:2]
    if n_exec is None:
        n_exec = h
    if not 1 <= n_exec <= h:
        raise ConfigError(f"n_exec must be in 1..H={h}, got {n_exec}")
    if jump == "same_time" and n_exec >= h:
        raise ConfigError("jump='same_time' needs n_exec < H (chunk k must extend past the switch)")
    ep = np.zeros(n, dtype=int) if episode is None else np.asarray(episode, dtype=object)
    if ep.shape != (n,):
        raise ValueError(f"episode needs one id per chunk ({n}), got shape {ep.shape}")
    vel = _rms_norm(a)
    acc = _rms_norm(np.diff(a, axis=1) / dt)
    jerk = _rms_norm(np.diff(a, n=2, axis=1) / dt**2)
    idx = n_exec - 1 if jump == "boundary" else n_exec
    same = ep[1:] == ep[:-1]
    jumps = np.linalg.norm(a[1:, 0] - a[:-1, idx], axis=1)[same.astype(bool)]
    return ChunkMetrics(vel, acc, jerk, jumps)


def _fmt_value(v: float) -> str:
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.2f}"


def _fmt_p(p: float) -> str:
    if p == 0.0:
        return "<1e-300"
    if p >= 1e-3:
        return f"{p:.3f}"
    mant, exp = f"{p:.1e}".split("e")
    return f"{mant}×10^{int(exp)}"


def smoothness_table(
    chunks_a: Sequence[ArrayLike] | ArrayLike,
    chunks_b: Sequence[ArrayLike] | ArrayLike,
    names: tuple[str, str] = ("Diff. Assist", "Ours"),
    dt: float = 1.0 / CONTROL_HZ,
    n_exec: int | None = None,
    jump: Literal["boundary", "same_time"] = "boundary",
    episode_a: Sequence[object] | None = None,
    episode_b: Sequence[object] | None = None,
    n_joints: int = ARM_DOF,
) -> SmoothnessTable:
    """Medians, ratio a/b and two-sided Mann-Whitney U p per metric (Table tab:smoothness)."""
    ma = chunk_metrics(chunks_a, dt, n_exec, jump, episode_a, n_joints)
    mb = chunk_metrics(chunks_b, dt, n_exec, jump, episode_b, n_joints)
    rows = []
    for key, label, unit in METRICS:
        xa, xb = getattr(ma, key), getattr(mb, key)
        if xa.size < 1 or xb.size < 1:
            raise ValueError(f"{label}: no values (need >= 2 consecutive chunks per method)")
        med_a, med_b = float(np.median(xa)), float(np.median(xb))
        res = sps.mannwhitneyu(xa, xb, alternative="two-sided", method="auto")
        rows.append(
            MetricRow(
                key,
                label,
                unit,
                med_a,
                med_b,
                med_a / med_b if med_b else float("inf"),
                float(res.statistic),
                float(res.pvalue),
                int(xa.size),
                int(xb.size),
            )
        )
    lines = [
        f"| Metric | {names[0]} | {names[1]} | Ratio | p-value |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.metric} ({r.unit}) | {_fmt_value(r.median_a)} | {_fmt_value(r.median_b)} | "
            f"{r.ratio:.1f}× | {_fmt_p(r.pvalue)} |"
        )
    return SmoothnessTable(names, tuple(rows), "\n".join(lines) + "\n")


def boundary_jumps(
    executed: Sequence[ArrayLike], new_chunk: Sequence[bool], mode: Sequence[str]
) -> NDArray[np.float64]:
    """The ``"boundary"`` jump measured on the executed command, for any execution schedule:
    ``||u_t - u_{t-1}||_2`` at every tick ``t`` whose command is a new chunk's first step
    (``new_chunk[t]``) while tick ``t-1`` ran in the same mode (the first chunk after a mode
    change starts from whatever that mode did, not from a chunk). It sees what the arm sees:
    with synchronous planning under a delay the robot side coasted to a stop in between, so the
    jump is the restart from rest; with real-time chunking it is the splice."""
    u = np.asarray(executed, dtype=np.float64)
    out = [
        np.linalg.norm(u[t] - u[t - 1])
        for t in range(1, len(u))
        if new_chunk[t] and mode[t] == mode[t - 1]
    ]
    return np.asarray(out, dtype=np.float64)
