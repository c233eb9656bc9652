"""Statistics of the paper's experiments (Sec. 5.1 and 5.2), as thin wrappers of SciPy/statsmodels.

* Omnibus: Kruskal-Wallis (:func:`kruskal_wallis`, the paper's); Friedman (:func:`friedman`).
* Post-hoc between subjects (Sec. 5.2): two-sided Mann-Whitney U per pair with two-stage
  Benjamini-Hochberg (``fdr_tsbh``; its adjusted p-values depend on ``alpha``) --
  :func:`pairwise_mannwhitney`; within subjects (Sec. 5.1): Wilcoxon signed-rank per pair with
  ``fdr_bh`` -- :func:`pairwise_wilcoxon`. Correlation: :func:`pearson`.
* :func:`compare_methods` runs the omnibus test then the post-hoc and renders a tidy table.

An undefined test (all values equal, every difference zero) gives ``nan`` with a ``note``, and
such a pair is left out of the correction. Effect sizes: rank-biserial
``r_rb = 2 U_a / (n_a n_b) - 1`` (Mann-Whitney), ``r = z / sqrt(n)`` (Wilcoxon). The SciPy
options for ties and zeros (all overridable) and why: ``docs/decisions.md``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from assistron.errors import ConfigError, DataError

CORRECTIONS: tuple[str, ...] = (
    "none",
    "bonferroni",
    "sidak",
    "holm-sidak",
    "holm",
    "simes-hochberg",
    "hommel",
    "fdr_bh",
    "fdr_by",
    "fdr_tsbh",
    "fdr_tsbky",
)
ZERO_METHODS: tuple[str, ...] = ("wilcox", "pratt", "zsplit")
PVALUE_METHODS: tuple[str, ...] = ("auto", "exact", "asymptotic")
OMNIBUS: tuple[str, ...] = ("kruskal", "friedman")
POSTHOC: tuple[str, ...] = ("mannwhitney", "wilcoxon")


@dataclass(frozen=True)
class OmnibusResult:
    """Kruskal-Wallis H (or Friedman chi^2) across groups."""

    test: str
    statistic: float
    pvalue: float
    df: int
    n_groups: int
    n_total: int
    note: str = ""


@dataclass(frozen=True)
class PairResult:
    """One post-hoc comparison ``a`` vs ``b``; ``pvalue_adj`` after the correction."""

    a: str
    b: str
    test: str
    statistic: float
    pvalue: float
    pvalue_adj: float
    reject: bool
    effect_size: float
    effect_name: str
    n_a: int
    n_b: int
    median_a: float
    median_b: float
    note: str = ""


@dataclass(frozen=True)
class PearsonResult:
    """Pearson's r with its two-sided p-value and 95% confidence interval (Fisher z)."""

    r: float
    pvalue: float
    n: int
    ci_low: float
    ci_high: float


@dataclass(frozen=True)
class Comparison:
    """Omnibus test, post-hoc pairs, the tidy table (list of dicts) and its markdown."""

    omnibus: OmnibusResult
    pairs: tuple[PairResult, ...]
    table: list[dict[str, Any]]
    markdown: str


# ----------------------------------------------------------------------------- validation


def _as_sample(name: str, values: ArrayLike, min_n: int = 2) -> NDArray[np.float64]:
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name}: values must be numeric ({exc})") from exc
    if x.ndim != 1:
        raise DataError(f"{name}: expected a 1-D array, got shape {x.shape}")
    if np.isnan(x).any():
        idx = np.flatnonzero(np.isnan(x)).tolist()
        raise DataError(f"{name}: NaN at positions {idx}; drop or impute them first")
    if not np.isfinite(x).all():
        raise DataError(f"{name}: infinite values are not allowed; drop them first")
    if x.size < min_n:
        raise DataError(f"{name}: needs at least {min_n} observations, got {x.size}")
    return x


def _as_groups(groups: Mapping[str, ArrayLike], min_groups: int = 2) -> dict[str, NDArray]:
    if not isinstance(groups, Mapping):
        raise ValueError("groups must be a mapping {name: values}")
    if len(groups) < min_groups:
        raise DataError(f"need at least {min_groups} groups, got {len(groups)}")
    return {str(k): _as_sample(f"group {str(k)!r}", v) for k, v in groups.items()}


def _as_paired(paired: Mapping[str, ArrayLike]) -> dict[str, NDArray]:
    out = _as_groups(paired)
    sizes = {k: v.size for k, v in out.items()}
    if len(set(sizes.values())) != 1:
        raise DataError(
            f"paired groups must have one value per subject, in the same order; sizes {sizes}"
        )
    return out


def _check_choice(name: str, value: str, options: Sequence[str]) -> None:
    if value not in options:
        raise ConfigError(f"unknown {name} {value!r}; choose one of {list(options)}")


# ----------------------------------------------------------------------------- tests


def kruskal_wallis(groups: Mapping[str, ArrayLike]) -> OmnibusResult:
    """Kruskal-Wallis H-test across independent groups (Sec. 5.1, 5.2), tie-corrected."""
    g = _as_groups(groups)
    allv = np.concatenate(list(g.values()))
    n_total, k = int(allv.size), len(g)
    if np.all(allv == allv[0]):
        return OmnibusResult("kruskal", math.nan, math.nan, k - 1, k, n_total, "all values equal")
    res = sps.kruskal(*g.values())
    return OmnibusResult("kruskal", float(res.statistic), float(res.pvalue), k - 1, k, n_total)


def friedman(paired: Mapping[str, ArrayLike]) -> OmnibusResult:
    """Friedman test for within-subject designs (alternative to KW; needs >= 3 conditions)."""
    g = _as_paired(paired)
    if len(g) < 3:
        raise DataError("the Friedman test needs at least 3 conditions")
    mat = np.column_stack(list(g.values()))
    k, n = len(g), mat.shape[0]
    if np.all(mat == mat[:, :1]):
        return OmnibusResult(
            "friedman", math.nan, math.nan, k - 1, k, n * k, "no within-subject differences"
        )
    res = sps.friedmanchisquare(*g.values())
    return OmnibusResult("friedman", float(res.statistic), float(res.pvalue), k - 1, k, n * k)


def adjust_pvalues(
    pvalues: ArrayLike, correction: str = "fdr_bh", alpha: float = 0.05
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """``(reject, p_adjusted)`` via statsmodels ``multipletests``; nan p-values are left out."""
    _check_choice("correction", correction, CORRECTIONS)
    p = np.asarray(pvalues, dtype=float)
    adj = np.full(p.shape, np.nan)
    rej = np.zeros(p.shape, dtype=bool)
    ok = np.isfinite(p)
    if not ok.any():
        return rej, adj
    if correction == "none":
        adj[ok] = p[ok]
        rej[ok] = p[ok] < alpha
    else:
        r, a, _, _ = multipletests(p[ok], alpha=alpha, method=correction)
        adj[ok], rej[ok] = a, r
    return rej, adj


def _pairs(names: Sequence[str]) -> list[tuple[str, str]]:
    return list(itertools.combinations(names, 2))


def _finish(raw: list[dict[str, Any]], correction: str, alpha: float) -> tuple[PairResult, ...]:
    rej, adj = adjust_pvalues([d["pvalue"] for d in raw], correction, alpha)
    return tuple(
        PairResult(**d, pvalue_adj=float(pa), reject=bool(rj))
        for d, pa, rj in zip(raw, adj, rej, strict=True)
    )


def pairwise_mannwhitney(
    groups: Mapping[str, ArrayLike],
    correction: str = "fdr_tsbh",
    alpha: float = 0.05,
    method: str = "auto",
) -> tuple[PairResult, ...]:
    """Two-sided Mann-Whitney U for every pair, two-stage BH corrected (Sec. 5.2).

    Effect size: rank-biserial correlation ``2 U_a / (n_a n_b) - 1``.
    """
    _check_choice("correction", correction, CORRECTIONS)
    _check_choice("method", method, PVALUE_METHODS)
    g = _as_groups(groups)
    raw = []
    for a, b in _pairs(list(g)):
        x, y = g[a], g[b]
        res = sps.mannwhitneyu(x, y, alternative="two-sided", method=method, use_continuity=True)
        u = float(res.statistic)
        raw.append(
            dict(
                a=a,
                b=b,
                test="mannwhitney",
                statistic=u,
                pvalue=float(res.pvalue),
                effect_size=2.0 * u / (x.size * y.size) - 1.0,
                effect_name="rank-biserial",
                n_a=int(x.size),
                n_b=int(y.size),
                median_a=float(np.median(x)),
                median_b=float(np.median(y)),
            )
        )
    return _finish(raw, correction, alpha)


def pairwise_wilcoxon(
    paired: Mapping[str, ArrayLike],
    correction: str = "fdr_bh",
    alpha: float = 0.05,
    zero_method: str = "wilcox",
    method: str = "auto",
) -> tuple[PairResult, ...]:
    """Wilcoxon signed-rank for every within-subject pair, BH corrected (Sec. 5.1).

    Values of each condition must be in the same subject order. Effect size ``r = z / sqrt(n)``.
    """
    _check_choice("correction", correction, CORRECTIONS)
    _check_choice("zero_method", zero_method, ZERO_METHODS)
    _check_choice("method", method, PVALUE_METHODS)
    g = _as_paired(paired)
    raw = []
    for a, b in _pairs(list(g)):
        x, y = g[a], g[b]
        d = x - y
        n_rank = int(np.count_nonzero(d)) if zero_method == "wilcox" else int(d.size)
        common = dict(
            a=a,
            b=b,
            test="wilcoxon",
            effect_name="r=z/sqrt(n)",
            n_a=int(x.size),
            n_b=int(y.size),
            median_a=float(np.median(x)),
            median_b=float(np.median(y)),
        )
        if not np.any(d):
            raw.append(
                dict(
                    common,
                    statistic=math.nan,
                    pvalue=math.nan,
                    effect_size=0.0,
                    note="all differences zero",
                )
            )
            continue
        res = sps.wilcoxon(
            x, y, zero_method=zero_method, correction=False, alternative="two-sided", method=method
        )
        # signed z of the positive-rank sum (two-sided z from SciPy is always <= 0)
        z = sps.wilcoxon(
            x,
            y,
            zero_method=zero_method,
            correction=False,
            alternative="greater",
            method="asymptotic",
        ).zstatistic
        raw.append(
            dict(
                common,
                statistic=float(res.statistic),
                pvalue=float(res.pvalue),
                effect_size=float(z) / math.sqrt(n_rank),
            )
        )
    return _finish(raw, correction, alpha)


def pearson(x: ArrayLike, y: ArrayLike) -> PearsonResult:
    """Pearson correlation with two-sided p-value (Sec. 5.1: r=0.762, p=0.001)."""
    xa, ya = _as_sample("x", x, 3), _as_sample("y", y, 3)
    if xa.size != ya.size:
        raise DataError(f"x and y must have the same length, got {xa.size} and {ya.size}")
    for name, v in (("x", xa), ("y", ya)):
        if np.all(v == v[0]):
            raise DataError(f"{name} is constant; the correlation is undefined")
    res = sps.pearsonr(xa, ya)
    ci = res.confidence_interval(0.95)
    return PearsonResult(
        float(res.statistic), float(res.pvalue), int(xa.size), float(ci.low), float(ci.high)
    )


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> dict[str, Any]:
    """Exact McNemar test (statsmodels) of paired binary outcomes ``a`` and ``b`` (the same
    items under two conditions): the discordant counts and the two-sided p-value."""
    from statsmodels.stats.contingency_tables import mcnemar

    if len(a) != len(b) or not len(a):
        raise DataError(f"paired outcomes need the same, non-zero length: {len(a)} vs {len(b)}")
    x, y = np.asarray(a, bool), np.asarray(b, bool)
    table = [[int(np.sum(x & y)), int(np.sum(x & ~y))], [int(np.sum(~x & y)), int(np.sum(~x & ~y))]]
    res = mcnemar(table, exact=True)
    return {"n": int(x.size), "only_a": table[0][1], "only_b": table[1][0], "p": float(res.pvalue)}


# ----------------------------------------------------------------------------- convenience


def stars(p: float) -> str:
    """``***`` p<0.001, ``**`` p<0.01, ``*`` p<0.05, ``ns`` otherwise (``n/a`` for nan)."""
    if not np.isfinite(p):
        return "n/a"
    return "***" if p < 1e-3 else "**" if p < 1e-2 else "*" if p < 0.05 else "ns"


def format_p(p: float) -> str:
    """Compact p-value: 3 decimals, scientific below 0.001, ``<1e-300`` on underflow."""
    if not np.isfinite(p):
        return "n/a"
    if p == 0.0:
        return "<1e-300"
    return f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}"


def _fmt(v: float) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.3g}"


def compare_methods(
    groups: Mapping[str, ArrayLike],
    posthoc: Literal["mannwhitney", "wilcoxon"] = "mannwhitney",
    correction: str | None = None,
    alpha: float = 0.05,
    omnibus: Literal["kruskal", "friedman"] = "kruskal",
    metric: str = "",
    **test_options: Any,
) -> Comparison:
    """Omnibus test then all-pairs post-hoc (Sec. 5.1/5.2), as a tidy table and markdown.

    ``posthoc="mannwhitney"`` (between subjects, default correction ``fdr_tsbh``, Sec. 5.2) or
    ``"wilcoxon"`` (paired, default ``fdr_bh``, Sec. 5.1). The post-hoc always runs; the table
    carries the omnibus p-value so a reader can gate on it. ``test_options`` go to the post-hoc
    function (``method``, ``zero_method``).
    """
    _check_choice("posthoc", posthoc, POSTHOC)
    _check_choice("omnibus", omnibus, OMNIBUS)
    if posthoc == "mannwhitney":
        corr = "fdr_tsbh" if correction is None else correction
        pairs = pairwise_mannwhitney(groups, corr, alpha, **test_options)
    else:
        corr = "fdr_bh" if correction is None else correction
        pairs = pairwise_wilcoxon(groups, corr, alpha, **test_options)
    omni = kruskal_wallis(groups) if omnibus == "kruskal" else friedman(groups)
    table = []
    for pr in pairs:
        row: dict[str, Any] = {"metric": metric} if metric else {}
        row.update(
            omnibus=omni.test,
            omnibus_stat=omni.statistic,
            omnibus_p=omni.pvalue,
            comparison=f"{pr.a} vs {pr.b}",
            correction=corr,
        )
        row.update({k: v for k, v in asdict(pr).items()})
        row["stars"] = stars(pr.pvalue_adj)
        table.append(row)
    return Comparison(omni, pairs, table, render_markdown(omni, pairs, corr, metric))


def render_markdown(
    omni: OmnibusResult, pairs: Sequence[PairResult], correction: str, metric: str = ""
) -> str:
    """Markdown: a heading line with the omnibus test, then one row per pair."""
    label = "H" if omni.test == "kruskal" else "chi2"
    head = f"**{metric}** " if metric else ""
    lines = [
        f"{head}{omni.test}: {label}({omni.df}) = {_fmt(omni.statistic)}, "
        f"p = {format_p(omni.pvalue)} (N = {omni.n_total})",
        "",
        f"| Comparison | median A | median B | statistic | p | p adj ({correction}) | effect | |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for pr in pairs:
        lines.append(
            f"| {pr.a} vs {pr.b} | {_fmt(pr.median_a)} | {_fmt(pr.median_b)} | "
            f"{_fmt(pr.statistic)} | {format_p(pr.pvalue)} | {format_p(pr.pvalue_adj)} | "
            f"{pr.effect_size:+.2f} | {stars(pr.pvalue_adj)} |"
        )
    return "\n".join(lines) + "\n"
