"""Tests of assistron.experiments.stats against SciPy/statsmodels and hand examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from assistron.experiments import stats

RNG = np.random.default_rng(0)
GROUPS = {
    "Direct": np.array([90.0, 85, 100, 95, 88, 92, 99, 105, 87, 93]),
    "Linear": np.array([80.0, 82, 91, 79, 85, 88, 77, 90, 84, 86]),
    "Posterior": np.array([70.0, 72, 75, 68, 80, 74, 71, 77, 69, 73]),
}


def test_kruskal_matches_scipy():
    res = stats.kruskal_wallis(GROUPS)
    ref = sps.kruskal(*GROUPS.values())
    assert res.statistic == pytest.approx(ref.statistic)
    assert res.pvalue == pytest.approx(ref.pvalue)
    assert (res.df, res.n_groups, res.n_total) == (2, 3, 30)


def test_kruskal_all_equal_is_nan_with_note():
    res = stats.kruskal_wallis({"a": [3, 3, 3], "b": [3, 3]})
    assert math.isnan(res.pvalue) and res.note


def test_bh_hand_example():
    rej, adj = stats.adjust_pvalues([0.01, 0.04, 0.03, 0.005], "fdr_bh")
    np.testing.assert_allclose(adj, [0.02, 0.04, 0.04, 0.02])
    assert rej.all()


def test_tsbh_hand_example():
    # stage 1 (BH at 0.05) rejects 2 of 8 -> m0 = 6; stage 2 BH at 0.05*8/6 rejects the same 2;
    # adjusted p = BH-adjusted p * m0/m (statsmodels' fdr_tsbh).
    p = [0.001, 0.008, 0.039, 0.041, 0.042, 0.06, 0.074, 0.205]
    rej, adj = stats.adjust_pvalues(p, "fdr_tsbh", alpha=0.05)
    bh = np.array([0.008, 0.032, 0.0672, 0.0672, 0.0672, 0.08, 0.074 * 8 / 7, 0.205])
    np.testing.assert_allclose(adj, bh * 6 / 8)
    assert rej.tolist() == [True, True] + [False] * 6


def test_adjust_nan_left_out():
    rej, adj = stats.adjust_pvalues([0.01, np.nan, 0.04], "fdr_bh")
    np.testing.assert_allclose(adj[[0, 2]], [0.02, 0.04])
    assert math.isnan(adj[1]) and not rej[1]


def test_pairwise_mannwhitney_matches_scipy_and_statsmodels():
    pairs = stats.pairwise_mannwhitney(GROUPS)
    assert [(p.a, p.b) for p in pairs] == [
        ("Direct", "Linear"),
        ("Direct", "Posterior"),
        ("Linear", "Posterior"),
    ]
    raw = []
    for p in pairs:
        ref = sps.mannwhitneyu(GROUPS[p.a], GROUPS[p.b], alternative="two-sided")
        assert p.statistic == pytest.approx(ref.statistic)
        assert p.pvalue == pytest.approx(ref.pvalue)
        raw.append(ref.pvalue)
    rej, adj, _, _ = multipletests(raw, alpha=0.05, method="fdr_tsbh")
    np.testing.assert_allclose([p.pvalue_adj for p in pairs], adj)
    assert [p.reject for p in pairs] == rej.tolist()
    # Direct vs Posterior: complete separation -> rank-biserial +1 (Direct larger)
    assert pairs[1].effect_size == pytest.approx(1.0)
    assert pairs[1].median_a == pytest.approx(np.median(GROUPS["Direct"]))


def test_pairwise_wilcoxon_matches_scipy_and_bh():
    paired = {k: v.copy() for k, v in GROUPS.items()}
    paired["Linear"][0] = paired["Direct"][0]  # one zero difference
    pairs = stats.pairwise_wilcoxon(paired)
    raw = []
    for p in pairs:
        ref = sps.wilcoxon(paired[p.a], paired[p.b], zero_method="wilcox")
        assert p.statistic == pytest.approx(ref.statistic)
        assert p.pvalue == pytest.approx(ref.pvalue)
        raw.append(ref.pvalue)
    np.testing.assert_allclose(
        [p.pvalue_adj for p in pairs], multipletests(raw, method="fdr_bh")[1]
    )
    pratt = stats.pairwise_wilcoxon(paired, zero_method="pratt")
    ref = sps.wilcoxon(paired["Direct"], paired["Linear"], zero_method="pratt")
    assert pratt[0].pvalue == pytest.approx(ref.pvalue)


def test_wilcoxon_effect_size_hand_value():
    # 10 positive, distinct differences: W+ = 55, mean 27.5, sd sqrt(10*11*21/24) -> z = 2.803
    a = np.arange(1.0, 11.0) + 10
    b = np.full(10, 10.0)
    (pr,) = stats.pairwise_wilcoxon({"a": a, "b": b})
    z = (55 - 27.5) / math.sqrt(10 * 11 * 21 / 24)
    assert pr.effect_size == pytest.approx(z / math.sqrt(10))
    (rev,) = stats.pairwise_wilcoxon({"b": b, "a": a})
    assert rev.effect_size == pytest.approx(-z / math.sqrt(10))


def test_wilcoxon_all_zero_pair_excluded_from_correction():
    x = np.array([1.0, 2, 3, 4, 5, 6])
    paired = {"a": x, "b": x.copy(), "c": x + np.array([1.0, 2, 3, 4, 5, 7])}
    pairs = stats.pairwise_wilcoxon(paired)
    assert math.isnan(pairs[0].pvalue) and math.isnan(pairs[0].pvalue_adj)
    assert pairs[0].note == "all differences zero" and not pairs[0].reject
    raw = [pairs[1].pvalue, pairs[2].pvalue]
    np.testing.assert_allclose(
        [pairs[1].pvalue_adj, pairs[2].pvalue_adj], multipletests(raw, method="fdr_bh")[1]
    )


def test_pearson_matches_scipy():
    x = RNG.normal(size=17)
    y = 0.8 * x + RNG.normal(scale=0.5, size=17)
    res = stats.pearson(x, y)
    ref = sps.pearsonr(x, y)
    assert (res.r, res.pvalue, res.n) == (
        pytest.approx(ref.statistic),
        pytest.approx(ref.pvalue),
        17,
    )
    assert res.ci_low < res.r < res.ci_high


def _with_r(r: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.random.default_rng(1).normal(size=n)
    z = np.random.default_rng(2).normal(size=n)
    xs = (x - x.mean()) / x.std()
    z = z - z.mean() - (z - z.mean()) @ xs / n * xs
    z /= z.std()
    return x, r * xs + math.sqrt(1 - r * r) * z


def test_pearson_paper_numbers_fit_n16():
    # Sec. 5.1: r=0.762, p=0.001 and r=-0.564, p=0.023 -- both fit n=16 (with n=17: 4e-4, 0.018)
    res = stats.pearson(*_with_r(0.762, 16))
    assert res.r == pytest.approx(0.762)
    assert round(res.pvalue, 3) == 0.001
    assert round(stats.pearson(*_with_r(-0.564, 16)).pvalue, 3) == 0.023
    assert round(stats.pearson(*_with_r(-0.564, 17)).pvalue, 3) == 0.018


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: stats.kruskal_wallis({"a": [1.0], "b": [1.0, 2]}), "at least 2"),
        (lambda: stats.kruskal_wallis({"a": [1.0, np.nan], "b": [1.0, 2]}), "NaN"),
        (lambda: stats.kruskal_wallis({"a": [1.0, 2]}), "at least 2 groups"),
        (lambda: stats.pairwise_mannwhitney(GROUPS, correction="fdr_xx"), "unknown correction"),
        (lambda: stats.pairwise_mannwhitney(GROUPS, method="perm"), "unknown method"),
        (lambda: stats.pairwise_wilcoxon(GROUPS, zero_method="x"), "unknown zero_method"),
        (lambda: stats.pairwise_wilcoxon({"a": [1.0, 2, 3], "b": [1.0, 2]}), "one value per"),
        (lambda: stats.pearson([1.0, 2, 3, 4], [1.0, 2, 3]), "same length"),
        (lambda: stats.pearson([1.0, 1, 1], [1.0, 2, 3]), "constant"),
        (lambda: stats.compare_methods(GROUPS, posthoc="ttest"), "unknown posthoc"),
        (lambda: stats.compare_methods(GROUPS, omnibus="anova"), "unknown omnibus"),
    ],
)
def test_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_compare_methods_table_and_markdown():
    comp = stats.compare_methods(GROUPS, metric="completion time")
    assert comp.omnibus.statistic == pytest.approx(sps.kruskal(*GROUPS.values()).statistic)
    assert len(comp.table) == 3
    row = comp.table[1]
    assert row["comparison"] == "Direct vs Posterior" and row["correction"] == "fdr_tsbh"
    assert row["pvalue_adj"] == comp.pairs[1].pvalue_adj and row["stars"] in ("*", "**", "***")
    assert "| Direct vs Posterior |" in comp.markdown and "kruskal: H(2)" in comp.markdown
    paired = stats.compare_methods(GROUPS, posthoc="wilcoxon", omnibus="friedman")
    assert paired.table[0]["correction"] == "fdr_bh"
    assert paired.omnibus.pvalue == pytest.approx(sps.friedmanchisquare(*GROUPS.values()).pvalue)


def test_format_helpers():
    assert stats.stars(0.0004) == "***" and stats.stars(0.2) == "ns"
    assert stats.stars(float("nan")) == "n/a"
    assert stats.format_p(0.0) == "<1e-300" and stats.format_p(2.5e-5) == "2.5e-05"


def test_exact_mcnemar_is_the_binomial_test_on_the_discordant_pairs():
    from math import comb

    from assistron.experiments.stats import mcnemar_exact

    a = [True] * 3 + [True] * 1 + [False] * 7 + [False] * 2  # both, only a, only b, neither
    b = [True] * 3 + [False] * 1 + [True] * 7 + [False] * 2
    res = mcnemar_exact(a, b)
    assert (res["n"], res["only_a"], res["only_b"]) == (13, 1, 7)
    closed = 2 * sum(comb(8, k) for k in range(2)) / 2**8  # two-sided binomial, n = 8, k <= 1
    assert res["p"] == pytest.approx(closed)
    with pytest.raises(ValueError, match="same, non-zero length"):
        mcnemar_exact([True], [True, False])
