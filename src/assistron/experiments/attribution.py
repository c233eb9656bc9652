"""Where shared autonomy helps and where it fails: per-episode, per-sub-task attribution.

From the harness's per-tick trace (``harness.Trace``) this computes, for every sub-task an
episode worked on (a sub-task redone later counts once): the time in each mode, automatic
handovers (AUTO -> ASSIST by ``I_ia``) and user takeovers, handovers per minute, AUTO stretches
that undo the user's progress (the hand's distance to the goal growing), the share of ASSIST time
in which the executed motion disagrees with the user's command (cosine < 0.3, commands of at
least ``MIN_COMMAND_MPS``), and for a failed sub-task its cause by the first rule that holds:
``never reached`` (never within ``REACH_M``), ``no handover`` (shared autonomy only),
``flapping`` (>= ``FLAP_PER_MIN`` switches a minute), ``fighting the prior`` (ASSIST >= 30% of the
time and disagreement in >= 30% of commanding ASSIST ticks), ``contact``. The goal is the
harness's per tick (the drawer handle while the grape's plan opens the drawer, else the reach
point). Each rule is a pure function (``tests/experiments/test_attribution.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from assistron.errors import DataError

REACH_M = 0.05
UNDO_M = 0.02
DISAGREE_COS = 0.3
MIN_COMMAND_MPS = 0.005
"""Commanded hand speed (m/s) below which a command's direction is not judged (a rotation-only
or tiny command has no direction the executed motion could disagree with)."""
FLAP_PER_MIN = 6.0
CAUSES = ("never reached", "no handover", "flapping", "fighting the prior", "contact")


@dataclass
class SubtaskStats:
    """One sub-task of one episode (seconds of simulated time, metres)."""

    subtask: str
    success: bool
    seconds: float
    mode_s: dict[str, float] = field(default_factory=dict)
    """Seconds in each mode."""
    handovers: int = 0
    """AUTO -> ASSIST switches the user did not ask for (``I_ia``)."""
    takeovers: int = 0
    """AUTO -> ASSIST switches the user asked for (``I_user``)."""
    switches: int = 0
    """Mode switches of any kind."""
    min_goal_dist: float | None = None
    """The hand's closest approach to the reach point (None: never measured)."""
    touched: bool = False
    """A finger touched the sub-task's object."""
    undo_s: float = 0.0
    """Seconds of AUTO stretches that undid progress (:func:`undo_stretches`)."""
    undo_m: float = 0.0
    """Metres those stretches took the hand away from the reach point."""
    assist_cmd_ticks: int = 0
    """ASSIST ticks in which the user commanded the hand."""
    disagree_ticks: int = 0
    """Those of them whose executed motion disagreed with the command (cosine <
    ``DISAGREE_COS``)."""
    cause: str | None = None
    """The failure cause (:func:`failure_cause`; None: succeeded)."""

    @property
    def per_min(self) -> float:
        return 60.0 / self.seconds if self.seconds > 0 else 0.0

    @property
    def disagree_share(self) -> float:
        return self.disagree_ticks / self.assist_cmd_ticks if self.assist_cmd_ticks else 0.0

    @property
    def assist_share(self) -> float:
        return self.mode_s.get("assist", 0.0) / self.seconds if self.seconds > 0 else 0.0


def command_cosine(want: np.ndarray, got: np.ndarray) -> float | None:
    """Cosine between the commanded hand velocity ``want`` and the executed one ``got`` (m/s,
    3-D), rounded to 3 decimals; None for a command under ``MIN_COMMAND_MPS`` (not judged),
    0.0 for an executed motion of zero."""
    norm_want = float(np.linalg.norm(want))
    if norm_want < MIN_COMMAND_MPS:
        return None
    norm = norm_want * float(np.linalg.norm(got))
    return round(float(want @ got) / norm, 3) if norm > 1e-12 else 0.0


def merged(a: SubtaskStats, b: SubtaskStats) -> SubtaskStats:
    """One sub-task's stats over two stretches of an episode (``b`` later: a redo)."""
    mode_s = dict(a.mode_s)
    for k, v in b.mode_s.items():
        mode_s[k] = mode_s.get(k, 0.0) + v
    dists = [x for x in (a.min_goal_dist, b.min_goal_dist) if x is not None]
    return SubtaskStats(
        a.subtask,
        b.success,
        a.seconds + b.seconds,
        mode_s,
        a.handovers + b.handovers,
        a.takeovers + b.takeovers,
        a.switches + b.switches,
        min(dists) if dists else None,
        a.touched or b.touched,
        a.undo_s + b.undo_s,
        a.undo_m + b.undo_m,
        a.assist_cmd_ticks + b.assist_cmd_ticks,
        a.disagree_ticks + b.disagree_ticks,
    )


def failure_cause(s: SubtaskStats, shared_autonomy: bool) -> str | None:
    """The first rule (module docstring) that explains a failed sub-task; None if it succeeded."""
    if s.success:
        return None
    if s.min_goal_dist is None or s.min_goal_dist > REACH_M:
        return "never reached"
    if shared_autonomy and s.handovers == 0 and s.takeovers == 0:
        return "no handover"
    if shared_autonomy and s.switches * s.per_min >= FLAP_PER_MIN:
        return "flapping"
    if shared_autonomy and s.assist_share >= 0.3 and s.disagree_share >= 0.3:
        return "fighting the prior"
    return "contact"


def undo_stretches(
    modes: Sequence[str],
    dist: Sequence[float | None],
    dt: float,
    aims: Sequence[str | None] | None = None,
):
    """(seconds, metres) of AUTO stretches over which the distance to the goal grew by more
    than ``UNDO_M``: the VLA undoing what the person (or it) had achieved. A stretch ends
    where the goal changes (``aims``: what the person aimed at each tick; None: one goal)."""
    seconds = metres = 0.0
    start = None
    for i in range(len(modes) + 1):
        auto = i < len(modes) and modes[i] == "auto" and dist[i] is not None
        if auto and start is not None and aims is not None and aims[i] != aims[start]:
            seconds, metres = _add_undo(seconds, metres, dist, start, i, dt)
            start = None
        if auto and start is None:
            start = i
        if not auto and start is not None:
            seconds, metres = _add_undo(seconds, metres, dist, start, i, dt)
            start = None
    return seconds, metres


def _add_undo(seconds, metres, dist, start: int, end: int, dt: float) -> tuple[float, float]:
    """The running (seconds, metres) with the AUTO stretch ``start:end`` added if it undid."""
    grew = dist[end - 1] - dist[start]
    if grew > UNDO_M:
        return seconds + (end - start) * dt, metres + grew
    return seconds, metres


def subtask_stats(tl: dict[str, list], lo: int, hi: int, name: str, ok: bool, dt: float):
    """The numbers of one sub-task from timeline rows ``lo:hi``."""
    modes, dist = tl["mode"][lo:hi], tl["goal_dist"][lo:hi]
    s = SubtaskStats(name, ok, (hi - lo) * dt)
    for m in modes:
        s.mode_s[m] = s.mode_s.get(m, 0.0) + dt
    for i in range(lo + 1, hi):
        prev, cur = tl["mode"][i - 1], tl["mode"][i]
        if prev != cur:
            s.switches += 1
        if prev == "auto" and cur == "assist":
            s.takeovers += bool(tl["i_user"][i])
            s.handovers += not tl["i_user"][i]
    aims = tl["aim"][lo:hi] if "aim" in tl else None
    s.undo_s, s.undo_m = undo_stretches(modes, dist, dt, aims)
    for i in range(lo, hi):
        if tl["mode"][i] == "assist" and tl["cos_user"][i] is not None:
            s.assist_cmd_ticks += 1
            s.disagree_ticks += tl["cos_user"][i] < DISAGREE_COS
    known = [d for d in dist if d is not None]
    s.min_goal_dist = min(known) if known else None
    s.touched = any(tl["touch"][lo:hi])
    return s


def episode_stats(result: dict[str, Any], dt: float = 1 / 15) -> list[SubtaskStats]:
    """Per-sub-task stats of one episode result (the harness's dict)."""
    tl = result.get("timeline") or {}
    if "subtask" not in tl:
        raise DataError(
            f"episode {result.get('key')} has no per-tick trace (recorded before attribution "
            "existed): re-run it"
        )
    shared = result["method"] == "assistron"
    by_name: dict[str, SubtaskStats] = {}
    names = tl["subtask"]
    i = 0
    while i < len(names):
        j = i
        while j < len(names) and names[j] == names[i]:
            j += 1
        if names[i] is not None:
            s = subtask_stats(tl, i, j, names[i], bool(result["success"].get(names[i])), dt)
            before = by_name.get(names[i])
            by_name[names[i]] = s if before is None else merged(before, s)
        i = j
    for s in by_name.values():
        s.cause = failure_cause(s, shared)
    return list(by_name.values())


def summarize(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per method: failure causes per sub-task, mode shares, handovers per minute, undo time,
    disagreement in ASSIST; plus the dominant causes over all failed sub-tasks."""
    by_method: dict[str, list[SubtaskStats]] = {}
    for r in results:
        by_method.setdefault(r["method"], []).extend(episode_stats(r))
    return {m: _method_summary(stats) for m, stats in by_method.items()}


def _method_summary(stats: list[SubtaskStats]) -> dict[str, Any]:
    causes: dict[str, dict[str, int]] = {}
    for s in stats:
        row = causes.setdefault(s.subtask, dict.fromkeys(CAUSES, 0) | {"success": 0})
        row[s.cause or "success"] += 1
    total = dict.fromkeys(CAUSES, 0)
    for row in causes.values():
        for c in CAUSES:
            total[c] += row[c]
    secs = sum(s.seconds for s in stats) or 1.0
    mode_s: dict[str, float] = {}
    for s in stats:
        for k, v in s.mode_s.items():
            mode_s[k] = mode_s.get(k, 0.0) + v
    return {
        "subtasks": len(stats),
        "causes_per_subtask": causes,
        "causes_total": total,
        "dominant_causes": sorted((c for c in CAUSES if total[c]), key=lambda c: -total[c]),
        "mode_share": {k: v / secs for k, v in sorted(mode_s.items())},
        "handovers_per_min": 60.0 * sum(s.handovers for s in stats) / secs,
        "takeovers_per_min": 60.0 * sum(s.takeovers for s in stats) / secs,
        "switches_per_min": 60.0 * sum(s.switches for s in stats) / secs,
        "undo_share": sum(s.undo_s for s in stats) / secs,
        "undo_m_total": sum(s.undo_m for s in stats),
        "assist_disagree_share": _ratio(stats, "disagree_ticks", "assist_cmd_ticks"),
        "per_subtask": [asdict(s) | {"assist_share": s.assist_share} for s in stats],
    }


def _ratio(stats: list[SubtaskStats], num: str, den: str) -> float | None:
    d = sum(getattr(s, den) for s in stats)
    return sum(getattr(s, num) for s in stats) / d if d else None


def markdown(summary: dict[str, Any], labels: dict[str, str] | None = None) -> str:
    """Tables: failure causes per method (and per sub-task), and the control numbers."""
    labels = labels or {}
    lines = [
        "| method | sub-tasks | " + " | ".join(CAUSES) + " | dominant |",
        "|---|---|" + "---|" * len(CAUSES) + "---|",
    ]
    for m, s in summary.items():
        t = s["causes_total"]
        lines.append(
            f"| {labels.get(m, m)} | {s['subtasks']} | "
            + " | ".join(str(t[c]) for c in CAUSES)
            + f" | {', '.join(s['dominant_causes'][:2]) or '-'} |"
        )
    lines += [
        "",
        "| method | AUTO / ASSIST / VOICE time | handovers/min | takeovers/min | "
        "switches/min | AUTO undoing progress | ASSIST disagreeing |",
        "|---|---|---|---|---|---|---|",
    ]
    for m, s in summary.items():
        ms = s["mode_share"]
        dis = s["assist_disagree_share"]
        lines.append(
            f"| {labels.get(m, m)} | {ms.get('auto', 0):.0%} / {ms.get('assist', 0):.0%} / "
            f"{ms.get('voice', 0):.0%} | {s['handovers_per_min']:.2f} | "
            f"{s['takeovers_per_min']:.2f} | {s['switches_per_min']:.2f} | "
            f"{s['undo_share']:.1%} | {'-' if dis is None else f'{dis:.0%}'} |"
        )
    return "\n".join(lines) + "\n"


def plot(summary: dict[str, Any], path, labels: dict[str, str] | None = None):
    """One panel per method: outcome of each sub-task (success or failure cause), stacked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = labels or {}
    methods = list(summary)
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.8), squeeze=False)
    colors = dict(zip(("success", *CAUSES), plt.cm.tab10(np.arange(6)), strict=True))
    for ax, m in zip(axes[0], methods, strict=True):
        rows = summary[m]["causes_per_subtask"]
        names = list(rows)
        bottom = np.zeros(len(names))
        for c in ("success", *CAUSES):
            v = np.array([rows[n][c] for n in names], float)
            ax.bar(range(len(names)), v, bottom=bottom, color=colors[c], label=c)
            bottom += v
        ax.set_xticks(range(len(names)), [n.replace("_", "\n") for n in names], fontsize=7)
        ax.set_title(labels.get(m, m))
        ax.set_ylabel("sub-task attempts")
    axes[0][-1].legend(fontsize=7, loc="upper right")
    fig.suptitle("Outcome of each sub-task: success or the first failure cause that holds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
