"""Tests of assistron.experiments.figures: files are produced, non-trivial, inputs checked."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.figure import Figure

from assistron.experiments import figures, stats

RNG = np.random.default_rng(0)


def _check_png(p: Path, min_w: int = 800) -> None:
    assert p.exists() and p.suffix == ".png" and p.stat().st_size > 15_000
    img = mpimg.imread(p)
    assert img.shape[1] >= min_w and img[..., :3].std() > 0.05


def test_objective_results(tmp_path):
    per = {
        "Direct": dict(
            completion_time=RNG.normal(306, 50, 17),
            partial_success=np.ones(17),
            active_share=dict(joystick=0.97),
        ),
        "VLA": dict(
            completion_time=np.full(17, 420.0),
            partial_success=RNG.choice([0, 0.2], 17),
            active_share=dict(voice=0.1),
        ),
        "Assistron": dict(
            completion_time=RNG.normal(324, 50, 17),
            partial_success=RNG.choice([0.8, 1.0], 17),
            active_share=dict(joystick=RNG.normal(0.417, 0.03, 17), voice=0.148),
        ),
    }
    p = figures.plot_objective_results(per, path=tmp_path / "obj.png")
    _check_png(p, 1200)
    bad = {"A": dict(completion_time=[1.0], partial_success=[91.3])}
    with pytest.raises(ValueError, match="fractions"):
        figures.plot_objective_results(bad, path=tmp_path / "bad.png")
    bad = {
        "A": dict(
            completion_time=[1.0], partial_success=[0.9], active_share=dict(joystick=0.8, voice=0.4)
        )
    }
    with pytest.raises(ValueError, match="sum to <= 1"):
        figures.plot_objective_results(bad, path=tmp_path / "bad.png")


def test_blending_with_given_and_computed_pairs(tmp_path):
    res = {
        m: dict(completion_time=RNG.normal(mu, 8, 16), trajectory_length=RNG.normal(l, 0.2, 16))
        for m, mu, l in (("Direct", 90, 2.4), ("Linear", 80, 2.3), ("Posterior", 65, 1.8))
    }
    p = figures.plot_blending(res, path=tmp_path / "auto.png")
    _check_png(p)
    pairs = {
        k: stats.pairwise_mannwhitney({m: v[k] for m, v in res.items()})
        for k in ("completion_time", "trajectory_length")
    }
    _check_png(figures.plot_blending(res, pairwise=pairs, path=tmp_path / "given.png"))


def test_significance_brackets_count():
    pairs = stats.pairwise_mannwhitney(
        {"a": np.arange(10.0), "b": np.arange(10.0) + 0.5, "c": np.arange(10.0) + 20}
    )
    ax = Figure().add_subplot()
    n = figures.significance_brackets(ax, {"a": 0, "b": 1, "c": 2}, pairs, y=1, step=0.1)
    assert n == sum(p.pvalue_adj < 0.05 for p in pairs) == 2
    assert {t.get_text() for t in ax.texts} <= {"*", "**", "***"}


def _timeline():
    t = np.arange(0, 120, 1 / 15)
    modes = np.where(t % 40 < 20, "Auto", np.where(t % 40 < 33, "Assist", "Voice")).tolist()
    texts = ["open the drawer", "put the grape in the drawer", "put the marker into the red cup"]
    prompts = [None if x < 2 else texts[min(int(x // 40), 2)] for x in t]
    p_it = 1 / (1 + np.exp(-3 * np.sin(t / 6)))
    return t, modes, prompts, p_it


def test_mode_timeline(tmp_path):
    t, modes, prompts, p_it = _timeline()
    _check_png(figures.plot_mode_timeline(t, modes, prompts, path=tmp_path / "a.png"), 1200)
    p = figures.plot_mode_timeline(
        t,
        modes,
        prompts,
        p_it=p_it,
        gripper_events=[(15.0, "close"), (50.0, "open"), 90.0],
        path=tmp_path / "b.png",
    )
    _check_png(p, 1200)
    assert mpimg.imread(p).shape[0] > mpimg.imread(tmp_path / "a.png").shape[0]
    with pytest.raises(ValueError, match="prompts has"):
        figures.plot_mode_timeline(t, modes, prompts[:-1], path=tmp_path / "c.png")
    with pytest.raises(ValueError, match="strictly increasing"):
        figures.plot_mode_timeline(t[::-1], modes, prompts, path=tmp_path / "c.png")


def test_p_it_trace_and_segments(tmp_path):
    t, _, _, p_it = _timeline()
    _check_png(figures.plot_p_it_trace(t, p_it, [12.0, 40.0], path=tmp_path / "p.png"))
    with pytest.raises(ValueError, match="p_it has"):
        figures.plot_p_it_trace(t, p_it[:-1], path=tmp_path / "q.png")
    segs = figures._segments(np.array([0.0, 1, 2, 3]), ["A", "A", "B", "A"])
    assert segs == [(0.0, 2.0, "A"), (2.0, 3.0, "B"), (3.0, 4.0, "A")]
