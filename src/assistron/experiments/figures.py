"""Figures of the paper's experiments (Sec. 5), drawn with matplotlib's object API (Agg, PNG).

* :func:`plot_objective_results` -- Fig. results(a): completion time, partial success, share of
  active input (joystick / voice / autonomous) per method.
* :func:`plot_blending` -- Fig. ablation: completion time and trajectory length with
  significance brackets from the pairwise Mann-Whitney + two-stage BH table (Sec. 5.2).
* :func:`plot_mode_timeline` -- Fig. demo_full / demos: control mode band (Auto / Assist / Voice /
  Stop), active prompt band (P1..Pn with a legend), optional p_it curve and gripper events.
* :func:`plot_p_it_trace` -- Fig. demos: p_it with the 0.5 threshold and gripper changes.

Figures are built on :class:`matplotlib.figure.Figure` (no pyplot state; PNG is rendered by the
Agg canvas whatever the global backend). Each function returns the saved :class:`Path`;
``path=None`` saves to ``outputs/figures/<default name>``.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from numpy.typing import ArrayLike, NDArray

from assistron.control.blenders import BLENDERS
from assistron.experiments import stats

METHOD_COLORS: dict[str, str] = {
    "Direct joystick": "#4C72B0",
    "VLA": "#DD8452",
    "Assistron": "#55A868",
}
"""The methods' colours by label; a blending's comes from its class (``Blender.color``)."""
MODE_COLORS: dict[str, str] = {
    "Auto": "#55A868",
    "Assist": "#DD8452",
    "Voice": "#4C72B0",
    "Stop": "#7F7F7F",
}
SHARE_COLORS: dict[str, str] = {"joystick": "#DD8452", "voice": "#4C72B0", "auto": "#C9D6C9"}
FIG_DIR = Path("outputs") / "figures"


def default_path(path: str | Path | None, name: str) -> Path:
    """``path`` (parents created) or ``outputs/figures/<name>``."""
    p = FIG_DIR / name if path is None else Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def color_of(name: str, i: int) -> str:
    """The colour of the method or blending labelled ``name`` (else matplotlib's ``Ci``)."""
    if name in METHOD_COLORS:
        return METHOD_COLORS[name]
    by_label = {getattr(c, "label", n): getattr(c, "color", None) for n, c in BLENDERS.items()}
    return by_label.get(name) or f"C{i % 10}"


def _vec(name: str, v: ArrayLike) -> NDArray[np.float64]:
    x = np.atleast_1d(np.asarray(v, dtype=float))
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"{name}: expected a non-empty 1-D array, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name}: contains NaN/Inf")
    return x


def significance_brackets(
    ax: Axes,
    x: Mapping[str, float],
    pairs: Sequence[stats.PairResult],
    y: float,
    step: float,
    alpha: float = 0.05,
    fontsize: float = 9,
) -> int:
    """Draw a bracket with stars for each pair with adjusted p < alpha; returns how many."""
    sig = [p for p in pairs if np.isfinite(p.pvalue_adj) and p.pvalue_adj < alpha]
    sig.sort(key=lambda p: abs(x[p.a] - x[p.b]))
    tick = step * 0.25
    for level, pr in enumerate(sig):
        x0, x1 = sorted((x[pr.a], x[pr.b]))
        yy = y + level * step
        ax.plot([x0, x0, x1, x1], [yy - tick, yy, yy, yy - tick], color="black", lw=0.9)
        ax.text(
            (x0 + x1) / 2,
            yy,
            stats.stars(pr.pvalue_adj),
            ha="center",
            va="bottom",
            fontsize=fontsize,
        )
    return len(sig)


def _strip(ax: Axes, pos: float, values: NDArray[np.float64], color: str, seed: int) -> None:
    jitter = np.random.default_rng(seed).uniform(-0.12, 0.12, values.size)
    ax.scatter(
        pos + jitter,
        values,
        s=16,
        color=color,
        edgecolor="black",
        linewidth=0.4,
        zorder=3,
        alpha=0.9,
    )


def _boxes(ax: Axes, data: Sequence[NDArray[np.float64]], names: Sequence[str]) -> None:
    for i, (v, n) in enumerate(zip(data, names, strict=True)):
        c = color_of(n, i)
        ax.boxplot(
            [v],
            positions=[i],
            widths=0.55,
            patch_artist=True,
            showfliers=False,
            boxprops=dict(facecolor=c, alpha=0.35, edgecolor=c),
            medianprops=dict(color="black"),
            whiskerprops=dict(color=c),
            capprops=dict(color=c),
        )
        _strip(ax, i, v, c, seed=i)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names)
    ax.grid(axis="y", alpha=0.3)


def plot_objective_results(
    per_method: Mapping[str, Mapping[str, Any]],
    path: str | Path | None = None,
    time_limit: float | None = 420.0,
    title: str = "Scene recovery: objective performance",
) -> Path:
    """Fig. results(a) (Sec. 5.1): completion time, partial success, active-input share.

    ``per_method[m]`` has ``completion_time`` (s, per user), ``partial_success`` (fraction 0..1
    per user) and optionally ``active_share`` = ``{"joystick": f, "voice": f}`` (fractions of the
    run, scalars or per-user arrays averaged); the rest is drawn as autonomous.
    """
    if not per_method:
        raise ValueError("per_method is empty")
    names = list(per_method)
    times = [_vec(f"{m}.completion_time", per_method[m]["completion_time"]) for m in names]
    succ = [_vec(f"{m}.partial_success", per_method[m]["partial_success"]) for m in names]
    for m, s in zip(names, succ, strict=True):
        if s.min() < 0 or s.max() > 1:
            raise ValueError(f"{m}.partial_success must be fractions in [0, 1]")
    out = default_path(path, "objective_results.png")
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    ax_t, ax_s, ax_a = fig.subplots(1, 3, gridspec_kw=dict(width_ratios=[1, 1, 1.1]))
    _boxes(ax_t, times, names)
    if time_limit is not None:
        ax_t.axhline(time_limit, color="red", ls="--", lw=1)
        ax_t.text(
            -0.45,
            time_limit * 1.01,
            f"time limit {time_limit:.0f} s",
            color="red",
            ha="left",
            va="bottom",
            fontsize=8,
        )
        ax_t.set_ylim(0, time_limit * 1.12)
    ax_t.set_ylabel("completion time (s)")
    ax_t.set_title("Completion time")
    _boxes(ax_s, [100 * s for s in succ], names)
    ax_s.set_ylim(-5, 110)
    ax_s.set_ylabel("partial success (%)")
    ax_s.set_title("Partial success (20% per sub-task)")
    for i, s in enumerate(succ):
        ax_s.text(i, 104, f"mean {100 * s.mean():.1f}%", ha="center", fontsize=8)
    joy, voice = [], []
    for m in names:
        share = per_method[m].get("active_share") or {}
        joy.append(float(np.mean(share.get("joystick", 0.0))))
        voice.append(float(np.mean(share.get("voice", 0.0))))
    joy_a, voice_a = np.array(joy), np.array(voice)
    if (joy_a < 0).any() or (voice_a < 0).any() or (joy_a + voice_a > 1 + 1e-9).any():
        raise ValueError("active_share fractions must be >= 0 and sum to <= 1")
    auto = 1.0 - joy_a - voice_a
    x = np.arange(len(names))
    bottom = np.zeros(len(names))
    for label, vals in (("joystick", joy_a), ("voice", voice_a), ("auto", auto)):
        ax_a.bar(
            x,
            100 * vals,
            bottom=100 * bottom,
            color=SHARE_COLORS[label],
            width=0.6,
            edgecolor="white",
            label={"auto": "autonomous"}.get(label, label),
        )
        for xi, b, v in zip(x, bottom, vals, strict=True):
            if v >= 0.06:
                ax_a.text(
                    xi, 100 * (b + v / 2), f"{100 * v:.1f}%", ha="center", va="center", fontsize=8
                )
        bottom = bottom + vals
    ax_a.set_xticks(x)
    ax_a.set_xticklabels(names)
    ax_a.set_ylim(0, 100)
    ax_a.set_ylabel("share of run duration (%)")
    ax_a.set_title("Active user input")
    ax_a.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.savefig(out, dpi=130)
    return out


def plot_blending(
    results: Mapping[str, Mapping[str, ArrayLike]],
    pairwise: Mapping[str, Sequence[stats.PairResult]] | None = None,
    path: str | Path | None = None,
    metrics: Sequence[tuple[str, str]] = (
        ("completion_time", "completion time (s)"),
        ("trajectory_length", "trajectory length (m)"),
    ),
    alpha: float = 0.05,
) -> Path:
    """Fig. ablation (Sec. 5.2): mean ± SEM bars, users as points, significance brackets.

    ``results[method][metric]`` are per-trial values. ``pairwise[metric]`` are post-hoc pairs
    (e.g. ``compare_methods(...).pairs``); ``None`` runs KW + Mann-Whitney + ``fdr_tsbh`` here.
    """
    if not results:
        raise ValueError("results is empty")
    names = list(results)
    out = default_path(path, "blending.png")
    fig = Figure(figsize=(4.2 * len(metrics), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    for k, (ax, (key, label)) in enumerate(zip(axes, metrics, strict=True)):
        vals = [_vec(f"{m}.{key}", results[m][key]) for m in names]
        if pairwise is not None and key in pairwise:
            pairs, head = tuple(pairwise[key]), ""
        else:
            comp = stats.compare_methods(dict(zip(names, vals, strict=True)), alpha=alpha)
            pairs = comp.pairs
            head = f"KW H={comp.omnibus.statistic:.2f}, p={stats.format_p(comp.omnibus.pvalue)}"
        means = np.array([v.mean() for v in vals])
        sem = np.array([v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else 0.0 for v in vals])
        x = np.arange(len(names))
        ax.bar(
            x,
            means,
            yerr=sem,
            capsize=4,
            width=0.6,
            alpha=0.55,
            color=[color_of(n, i) for i, n in enumerate(names)],
            edgecolor="black",
            lw=0.6,
        )
        for i, v in enumerate(vals):
            _strip(ax, i, v, color_of(names[i], i), seed=10 * k + i)
        ymax = max(float(v.max()) for v in vals)
        step = 0.08 * ymax
        n_sig = significance_brackets(
            ax, dict(zip(names, x, strict=True)), pairs, y=ymax + step, step=step, alpha=alpha
        )
        ax.set_ylim(0, ymax + step * (n_sig + 1.5))
        ax.set_xticks(x)
        ax.set_xticklabels(names)
        ax.set_ylabel(label)
        sub = f"({chr(97 + k)}) {label.split(' (')[0].capitalize()}"
        ax.set_title(sub + (f"\n{head}" if head else ""), fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(
        "Policy blending ablation: Mann-Whitney U + two-stage BH (* p<.05, ** p<.01, *** p<.001)",
        fontsize=10,
    )
    fig.savefig(out, dpi=130)
    return out


def _segments(times: NDArray[np.float64], labels: Sequence[Any]) -> list[tuple[float, float, Any]]:
    """Runs of equal labels as ``(start, end, label)``; a sample lasts until the next one."""
    if len(times) < 2:
        raise ValueError("need at least 2 time samples")
    dt_last = float(times[-1] - times[-2])
    ends = np.append(times[1:], times[-1] + dt_last)
    segs: list[tuple[float, float, Any]] = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            segs.append((float(times[start]), float(ends[i - 1]), labels[start]))
            start = i
    return segs


def _check_times(times: ArrayLike, *others: tuple[str, Sequence[Any] | None]) -> NDArray:
    t = _vec("times", times)
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("times must be strictly increasing")
    for name, seq in others:
        if seq is not None and len(seq) != t.size:
            raise ValueError(f"{name} has {len(seq)} samples, times has {t.size}")
    return t


def _p_it_axes(
    ax: Axes,
    t: NDArray,
    p_it: ArrayLike,
    threshold: float,
    gripper: Sequence[Any] | None,
) -> None:
    p = _vec("p_it", p_it)
    ax.plot(t, p, color="black", lw=1.3, label=r"$p_{it}$")
    ax.axhline(threshold, color="red", ls="--", lw=1, label=f"threshold {threshold:g}")
    ax.fill_between(
        t,
        0,
        1,
        where=p > threshold,
        color="red",
        alpha=0.08,
        step="post",
        label=r"$p_{it}$ > threshold",
    )
    for i, ev in enumerate(gripper or ()):
        te, kind = (ev, "") if np.isscalar(ev) else (float(ev[0]), str(ev[1]))
        style = dict(close=("#8B008B", "-"), open=("#008B8B", "-.")).get(kind, ("#8B008B", "-"))
        lab = None
        if i == 0 or kind:
            lab = f"gripper {kind}" if kind else "gripper change"
        ax.axvline(float(te), color=style[0], ls=style[1], lw=1.2, label=lab)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    ax.legend(
        uniq.values(),
        uniq.keys(),
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        fontsize=8,
        frameon=False,
    )
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel(r"$p_{it}$")
    ax.grid(alpha=0.3)


def plot_mode_timeline(
    times: ArrayLike,
    modes: Sequence[str],
    prompts: Sequence[str | None],
    p_it: ArrayLike | None = None,
    gripper_events: Sequence[float | tuple[float, str]] | None = None,
    path: str | Path | None = None,
    threshold: float = 0.5,
    title: str = "Control mode and active prompt over time",
) -> Path:
    """Fig. demo_full / demos (Sec. 5.1, 5.3): mode band, prompt band (P1..Pn), optional p_it.

    ``modes[i]`` in Auto / Assist / Voice / Stop (others get a grey), ``prompts[i]`` the text of
    the active prompt (``None``/``""`` for none) at ``times[i]`` (s). Prompts are numbered in
    order of first use. ``gripper_events``: times, or ``(time, "close"|"open")`` pairs.
    """
    t = _check_times(times, ("modes", modes), ("prompts", prompts))
    # the loop logs Mode values ("auto", "assist", ...); the figure labels them as the paper
    modes = [m.capitalize() if m.capitalize() in MODE_COLORS else m for m in modes]
    prompt_ids: dict[str, int] = {}
    for pr in prompts:
        if pr and pr not in prompt_ids:
            prompt_ids[pr] = len(prompt_ids) + 1
    out = default_path(path, "mode_timeline.png")
    with_p = p_it is not None
    n_leg = (len(prompt_ids) + 1) // 2
    ratios = [0.7, 0.7] + ([2.4] if with_p else []) + ([0.28 * n_leg + 0.1] if n_leg else [])
    fig = Figure(figsize=(12, 0.9 + sum(ratios)), layout="constrained")
    gs = fig.add_gridspec(len(ratios), 1, height_ratios=ratios)
    ax_m = fig.add_subplot(gs[0])
    ax_p = fig.add_subplot(gs[1], sharex=ax_m)
    axes = [ax_m, ax_p] + ([fig.add_subplot(gs[2], sharex=ax_m)] if with_p else [])
    mode_segs = _mode_band(ax_m, t, modes)
    total = float(mode_segs[-1][1] - mode_segs[0][0])
    cmap = [f"C{i % 10}" for i in range(max(1, len(prompt_ids)))]
    _prompt_band(ax_p, t, prompts, prompt_ids, cmap, total)
    for ax in (ax_m, ax_p):
        ax.set_ylim(0, 1)
        ax.tick_params(axis="y", length=0)
        ax.tick_params(axis="x", labelbottom=False)
        for side in ("top", "right", "left"):
            ax.spines[side].set_visible(False)
    if with_p:
        _p_it_axes(axes[2], t, p_it, threshold, gripper_events)  # type: ignore[arg-type]
    axes[-1].tick_params(axis="x", labelbottom=True)
    if n_leg:
        ax_l = fig.add_subplot(gs[-1])
        ax_l.axis("off")
        ax_l.legend(
            [Patch(color=cmap[k - 1], alpha=0.45) for k in prompt_ids.values()],
            [
                textwrap.shorten(f"P{k}: {txt}", 70, placeholder="…")
                for txt, k in prompt_ids.items()
            ],
            loc="upper left",
            ncols=2,
            fontsize=8,
            frameon=False,
            title="prompts",
            title_fontsize=8,
            alignment="left",
        )
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(mode_segs[0][0], mode_segs[-1][1])
    fig.suptitle(title)
    fig.savefig(out, dpi=130)
    return out


def _mode_band(ax: Axes, t: NDArray[np.float64], modes: Sequence[str]) -> list:
    """The mode band with its legend (time share per mode); the mode segments."""
    mode_segs = _segments(t, list(modes))
    total = float(mode_segs[-1][1] - mode_segs[0][0])
    seen_modes: list[str] = []
    for s, e, m in mode_segs:
        ax.broken_barh([(s, e - s)], (0, 1), color=MODE_COLORS.get(m, "#BBBBBB"))
        if m not in seen_modes:
            seen_modes.append(m)
    shares = {m: sum(e - s for s, e, mm in mode_segs if mm == m) / total for m in seen_modes}
    ax.legend(
        [Patch(color=MODE_COLORS.get(m, "#BBBBBB")) for m in seen_modes],
        [f"{m} ({100 * shares[m]:.0f}%)" for m in seen_modes],
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        fontsize=8,
        frameon=False,
        title="mode (time share)",
        title_fontsize=8,
    )
    ax.set_yticks([0.5])
    ax.set_yticklabels(["mode"])
    return mode_segs


def _prompt_band(
    ax: Axes,
    t: NDArray[np.float64],
    prompts: Sequence[str | None],
    prompt_ids: dict[str, int],
    cmap: list[str],
    total: float,
) -> None:
    """The prompt band: each active prompt's stretch in its colour, labelled P1..Pn."""
    for s, e, pr in _segments(t, [p or "" for p in prompts]):
        if not pr:
            continue
        k = prompt_ids[pr]
        ax.broken_barh(
            [(s, e - s)], (0, 1), color=cmap[k - 1], alpha=0.45, edgecolor="black", lw=0.5
        )
        if (e - s) > 0.025 * total:
            ax.text((s + e) / 2, 0.5, f"P{k}", ha="center", va="center", fontsize=8)
    ax.set_yticks([0.5])
    ax.set_yticklabels(["prompt"])


def plot_p_it_trace(
    times: ArrayLike,
    p_it: ArrayLike,
    gripper_changes: Sequence[float | tuple[float, str]] = (),
    threshold: float = 0.5,
    path: str | Path | None = None,
    title: str = "Interaction probability",
) -> Path:
    """Fig. demos (Sec. 5.3): p_it over time, the threshold and gripper-change markers."""
    t = _check_times(times, ("p_it", list(np.atleast_1d(np.asarray(p_it)))))
    out = default_path(path, "p_it_trace.png")
    fig = Figure(figsize=(10, 3.0), layout="constrained")
    ax = fig.add_subplot()
    _p_it_axes(ax, t, p_it, threshold, gripper_changes)
    ax.set_xlabel("time (s)")
    ax.set_xlim(t[0], t[-1])
    ax.set_title(title)
    fig.savefig(out, dpi=130)
    return out
