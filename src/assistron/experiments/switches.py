"""Why control keeps changing hands: the anatomy of an episode's mode switches.

From the per-tick trace the harness keeps (``harness.Trace``: mode, ``i_user``, ``i_ia``,
``p_it``) this splits an episode into stretches of one mode and classifies every switch:

* into ASSIST: a **takeover** (the person's own input, ``I_user``) or a **handover** (the
  detector, ``I_ia``);
* out of ASSIST into AUTO: how long the person had been idle (the ASSIST hold's expiry is
  ``hold_s + 1 tick``) and ``p_it`` then (None: not evaluated);
* an AUTO stretch after ASSIST that ends in a takeover is a **retake**: the prior got the arm
  back and the person took it away again, ``auto_s`` later. A retake within ``RETAKE_S`` of
  AUTO resuming is the flapping cycle (the person lets go, the hold expires, the prior goes
  wrong, the person takes over again).

Each function is pure (tested in ``tests/experiments/test_switches.py``).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

RETAKE_S = 4.0
"""An AUTO stretch shorter than this that ends in a takeover counts as a quick retake."""


@dataclass(frozen=True)
class Stretch:
    """One run of a single mode: ``mode``, first tick ``start``, ``ticks`` long."""

    mode: str
    start: int
    ticks: int


def stretches(modes: Sequence[str]) -> list[Stretch]:
    """The runs of equal modes, in order."""
    out: list[Stretch] = []
    start = 0
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            out.append(Stretch(modes[start], start, i - start))
            start = i
    return out


def idle_ticks_before(i_user: Sequence[bool], tick: int) -> int:
    """Ticks since the person's last input before ``tick`` (``tick`` if never)."""
    for k in range(tick - 1, -1, -1):
        if i_user[k]:
            return tick - 1 - k
    return tick


@dataclass
class SwitchAnatomy:
    """One episode's (or many episodes') switches, in seconds."""

    seconds: float = 0.0
    takeovers: int = 0
    handovers: int = 0
    assist_exits: int = 0
    retakes: int = 0
    quick_retakes: int = 0
    auto_s: list[float] = field(default_factory=list)
    assist_s: list[float] = field(default_factory=list)
    idle_at_exit_s: list[float] = field(default_factory=list)
    p_it_at_exit: list[float | None] = field(default_factory=list)
    auto_before_retake_s: list[float] = field(default_factory=list)

    def add(self, other: SwitchAnatomy) -> None:
        for name, value in vars(other).items():
            setattr(self, name, getattr(self, name) + value)

    def summary(self) -> dict[str, Any]:
        def q(xs: list[float]) -> list[float] | None:
            return [round(float(v), 2) for v in np.percentile(xs, [25, 50, 75])] if xs else None

        per_min = 60.0 / self.seconds if self.seconds else 0.0
        switches = len(self.auto_s) + len(self.assist_s)
        return {
            "switches_per_min": round(switches * per_min, 2),
            "takeovers_per_min": round(self.takeovers * per_min, 2),
            "handovers_per_min": round(self.handovers * per_min, 2),
            "retakes_per_min": round(self.retakes * per_min, 2),
            "quick_retake_share": round(self.quick_retakes / self.retakes, 3)
            if self.retakes
            else None,
            "auto_stretch_s_quartiles": q(self.auto_s),
            "assist_stretch_s_quartiles": q(self.assist_s),
            "idle_at_assist_exit_s_quartiles": q(self.idle_at_exit_s),
            "auto_before_retake_s_quartiles": q(self.auto_before_retake_s),
        }


def anatomy(timeline: dict[str, list], dt: float = 1 / 15) -> SwitchAnatomy:
    """The :class:`SwitchAnatomy` of one episode's trace (module docstring)."""
    modes, i_user, p_it = timeline["mode"], timeline["i_user"], timeline["p_it"]
    out = SwitchAnatomy(seconds=len(modes) * dt)
    runs = stretches(modes)
    for k, (prev, cur) in enumerate(itertools.pairwise(runs)):
        length = prev.ticks * dt
        if prev.mode == "auto":
            out.auto_s.append(length)
        if prev.mode == "assist":
            out.assist_s.append(length)
        if cur.mode == "assist" and prev.mode == "auto":
            took = bool(i_user[cur.start])
            out.takeovers += took
            out.handovers += not took
            if took and k > 0 and runs[k - 1].mode == "assist":  # the prior had it back
                out.retakes += 1
                out.auto_before_retake_s.append(length)
                out.quick_retakes += length < RETAKE_S
        if prev.mode == "assist" and cur.mode == "auto":
            out.assist_exits += 1
            out.idle_at_exit_s.append(idle_ticks_before(i_user, cur.start) * dt)
            out.p_it_at_exit.append(p_it[cur.start])
    return out


def summarize(results: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method, the pooled anatomy of its episodes' switches."""
    pooled: dict[str, SwitchAnatomy] = {}
    for r in results:
        tl = r.get("timeline") or {}
        if "mode" not in tl or "i_user" not in tl:
            continue
        pooled.setdefault(r["method"], SwitchAnatomy()).add(anatomy(tl))
    return {m: a.summary() for m, a in pooled.items()}
