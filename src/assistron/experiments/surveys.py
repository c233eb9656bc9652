"""User-study questionnaires (paper Appendix "User Study Questionnaires", analysis of Sec. 5.1).

Instruments (every answer an integer on a 7-point scale, 1..7):

* ``satisfaction`` -- items ``Q1``..``Q7`` (1 = strongly disagree .. 7 = strongly agree; higher
  is better): Q1 quick, Q2 did what I wanted, Q3 reuse, Q4 easy to use, Q5 trust, Q6 low
  workload, Q7 safe.
* ``nasa_tlx`` -- items ``mental``, ``physical``, ``temporal``, ``performance``, ``effort``,
  ``frustration`` (1 = low .. 7 = high; ``performance`` runs 1 = perfect .. 7 = failure, so lower
  is better for every TLX item).

CSV schema (long format, one answer per row; see ``docs/surveys.md``)::

    # lines starting with '#' are comments; blank lines are skipped
    participant,method,instrument,item,score
    P01,Direct,satisfaction,Q1,5
    P01,Direct,nasa_tlx,mental,4

Extra columns are ignored; a column named twice is an error. The file is UTF-8 (a leading
byte-order mark, as spreadsheet programs write it, is allowed); lines end in ``\n``, ``\r\n``
or ``\r``, and a quoted field cannot span lines. ``score`` is written in ASCII digits.
``method`` must be one of the study's methods (default ``Direct``,
``VLA``, ``Assistron``), in any case or as the CLI names them (``direct``, ``vla``,
``assistron``; :mod:`assistron.control.methods`); a ``methods`` argument may spell them either way
too (:func:`study_methods`). Loading collects every problem (missing columns,
unknown method / instrument / item, non-integer or out-of-range score, duplicate
(participant, method, instrument, item)) and raises one :class:`SurveyError` naming each
offending line and its fix.

Analysis (the paper's procedure): per item, Kruskal-Wallis across methods, then Wilcoxon
signed-rank for every pair of methods with Benjamini-Hochberg over that item's pairs.
``example_survey.csv`` in ``assistron/experiments/data`` is *synthetic* (see
:func:`synthetic_survey`), not the paper's data.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from numpy.typing import NDArray

from assistron.errors import ConfigError, DataError, MissingFileError
from assistron.experiments import stats
from assistron.experiments.figures import color_of, default_path, significance_brackets

COLUMNS: tuple[str, ...] = ("participant", "method", "instrument", "item", "score")
DEFAULT_METHODS: tuple[str, ...] = ("Direct", "VLA", "Assistron")
SCALE: tuple[int, int] = (1, 7)
SATISFACTION_ITEMS: dict[str, str] = {
    "Q1": "Quick",
    "Q2": "Wanted",
    "Q3": "Reuse",
    "Q4": "Easy to use",
    "Q5": "Trust",
    "Q6": "Low workload",
    "Q7": "Safe",
}
NASA_TLX_ITEMS: dict[str, str] = {
    "mental": "Mental",
    "physical": "Physical",
    "temporal": "Temporal",
    "performance": "Performance",
    "effort": "Effort",
    "frustration": "Frustration",
}
INSTRUMENTS: dict[str, dict[str, str]] = {
    "satisfaction": SATISFACTION_ITEMS,
    "nasa_tlx": NASA_TLX_ITEMS,
}
HIGHER_IS_BETTER: dict[str, bool] = {"satisfaction": True, "nasa_tlx": False}
EXAMPLE_CSV = Path(__file__).with_name("data") / "example_survey.csv"


class SurveyError(ConfigError):
    """Invalid survey file; the message lists each offending line and how to fix it.

    A :class:`~assistron.errors.ConfigError` (so also a ``ValueError``): the CLI prints it
    without a traceback."""


_SCORE_RE = re.compile(r"[+-]?[0-9]{1,32}")
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


@dataclass(frozen=True)
class Response:
    """One answer; ``line`` is its 1-based line number in the source file (0 if synthetic)."""

    participant: str
    method: str
    instrument: str
    item: str
    score: int
    line: int = 0


@dataclass(frozen=True)
class SurveyData:
    """All answers of a study and the methods it compares (in display order)."""

    responses: tuple[Response, ...]
    methods: tuple[str, ...] = DEFAULT_METHODS


@dataclass(frozen=True)
class SurveyAnalysis:
    """Tidy table (one row per item and pair), markdown, and the per-item comparisons."""

    table: list[dict[str, Any]]
    markdown: str
    comparisons: dict[tuple[str, str], stats.Comparison]


# ----------------------------------------------------------------------------- loading


def study_method(value: str, methods: Sequence[str]) -> str | None:
    """The study method a CSV value names: the same text in any case, or the same registered
    method (its name or its label, :func:`assistron.control.methods.get_method`), so ``vla``,
    ``VLA`` and ``Direct joystick`` / ``direct`` are accepted as the CLI spells them."""
    from assistron.control.methods import get_method

    def canonical(text: str) -> str:
        try:
            return get_method(text).name
        except ValueError:
            return text.strip().lower()

    want = canonical(value)
    return next((m for m in methods if canonical(m) == want), None)


def study_methods(methods: Sequence[str]) -> tuple[str, ...]:
    """The study's names of ``methods`` however they are spelled: a method of
    :data:`DEFAULT_METHODS` by its display name (``direct``, ``Direct joystick`` -> ``Direct``,
    through :func:`study_method`), any other as given."""
    return tuple(study_method(m, DEFAULT_METHODS) or m for m in methods)


def _row_errors(
    lineno: int, row: dict[str, str], methods: Sequence[str]
) -> tuple[list[str], Response | None]:
    errs: list[str] = []
    where = f"line {lineno}"
    for col in COLUMNS:
        if not row.get(col, "").strip():
            errs.append(f"{where}: empty '{col}'; fill it in")
    if errs:
        return errs, None
    part, method = row["participant"].strip(), row["method"].strip()
    inst, item, raw = row["instrument"].strip(), row["item"].strip(), row["score"].strip()
    study = study_method(method, methods)
    if study is None:
        errs.append(f"{where}: unknown method {method!r}; use one of {list(methods)}")
    else:
        method = study
    if inst not in INSTRUMENTS:
        errs.append(f"{where}: unknown instrument {inst!r}; use one of {list(INSTRUMENTS)}")
    elif item not in INSTRUMENTS[inst]:
        errs.append(f"{where}: unknown {inst} item {item!r}; use one of {list(INSTRUMENTS[inst])}")
    score = None
    if _SCORE_RE.fullmatch(raw):  # ASCII digits only: int() would also take '0_5' or '\u0665'
        score = int(raw)
    else:
        errs.append(
            f"{where}: non-integer answer {raw!r}; answers are whole numbers {SCALE[0]}..{SCALE[1]}"
        )
    if score is not None and not SCALE[0] <= score <= SCALE[1]:
        errs.append(f"{where}: answer {score} out of range; use {SCALE[0]}..{SCALE[1]}")
        score = None
    if errs or score is None:
        return errs, None
    return [], Response(part, method, inst, item, score, lineno)


def parse_survey_csv(
    text: str, methods: Sequence[str] = DEFAULT_METHODS, source: str = "<string>"
) -> SurveyData:
    """Parse and validate long-format survey CSV text (schema in the module docstring).

    Raises:
        SurveyError: listing every offending line (1-based, as an editor counts them).
    """
    methods = study_methods(methods)
    text = text.removeprefix("\ufeff")
    # Only \n, \r\n and \r end a line (str.splitlines would also split on \v, \f, \x1c..,
    # \u2028 and shift every line number after them). Each line is one CSV record.
    numbered = [
        (i, ln)
        for i, ln in enumerate(_LINE_BREAK.split(text), 1)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not numbered:
        raise SurveyError(f"{source}: no header line; expected {','.join(COLUMNS)}")
    errors: list[str] = []
    rows: list[tuple[int, list[str]]] = []
    for lineno, ln in numbered:
        try:
            rows.append((lineno, next(csv.reader([ln], strict=True))))
        except csv.Error as exc:
            errors.append(
                f"line {lineno}: not a valid CSV record ({exc}); check the quotes (a quoted "
                "field must end on the same line) and the field's length"
            )
    if not rows or rows[0][0] != numbered[0][0]:
        raise SurveyError(
            f"{source}: the header line is not valid CSV:\n  "
            + (errors[0] if errors else "no header")
        )
    header = [h.strip() for h in rows[0][1]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise SurveyError(
            f"{source} line {numbered[0][0]}: missing column(s) {missing}; the header must "
            f"contain {','.join(COLUMNS)} (got {','.join(header)})"
        )
    twice = sorted({h for h in header if header.count(h) > 1 and h})
    if twice:
        raise SurveyError(
            f"{source} line {numbered[0][0]}: column(s) {twice} appear more than once in the "
            "header; keep one of each"
        )
    out: list[Response] = []
    seen: dict[tuple[str, str, str, str], int] = {}
    for lineno, values in rows[1:]:
        if len(values) != len(header):
            errors.append(f"line {lineno}: {len(values)} fields, header has {len(header)}")
            continue
        errs, resp = _row_errors(lineno, dict(zip(header, values, strict=True)), methods)
        errors.extend(errs)
        if resp is None:
            continue
        key = (resp.participant, resp.method, resp.instrument, resp.item)
        if key in seen:
            errors.append(
                f"line {lineno}: duplicate answer for participant {key[0]!r}, method {key[1]!r},"
                f" {key[2]} item {key[3]!r} (first on line {seen[key]}); keep only one"
            )
            continue
        seen[key] = lineno
        out.append(resp)
    if errors:
        shown = errors[:25]
        more = f"\n  ... and {len(errors) - 25} more" if len(errors) > 25 else ""
        raise SurveyError(f"{source}: {len(errors)} problem(s):\n  " + "\n  ".join(shown) + more)
    return SurveyData(tuple(out), tuple(methods))


def load_survey(path: str | Path, methods: Sequence[str] = DEFAULT_METHODS) -> SurveyData:
    """Load and validate a long-format survey CSV file (see the module docstring).

    Raises:
        MissingFileError: no file at ``path``.
        SurveyError: the file is unreadable, not UTF-8, or not a valid survey.
    """
    p = Path(path)
    if not p.exists():
        raise MissingFileError(f"no survey file at {p}; pass the path of a CSV ({EXAMPLE_CSV})")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SurveyError(f"{p}: cannot read the survey file ({exc.strerror or exc})") from exc
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise SurveyError(
            f"{p} line {line}: not UTF-8 text (byte {raw[exc.start]:#04x}); save the file as "
            "CSV UTF-8"
        ) from exc
    return parse_survey_csv(text, methods, source=str(p))


def write_survey_csv(data: SurveyData, path: str | Path, comment: str = "") -> Path:
    """Write ``data`` in the long schema; ``comment`` lines are prefixed with ``#``.

    What :func:`load_survey` reads back is exactly ``data``: a row whose participant starts
    with ``#`` is quoted (unquoted it would read as a comment and be lost), and a field with a
    line break or surrounding whitespace, which could not be read back, is a ``ValueError``.
    """
    p = Path(path)
    buf = io.StringIO()
    for ln in comment.splitlines():
        buf.write(f"# {ln}\n" if ln else "#\n")
    w = csv.writer(buf, lineterminator="\n")
    quoted = csv.writer(buf, lineterminator="\n", quoting=csv.QUOTE_ALL)
    w.writerow(COLUMNS)
    for r in data.responses:
        row = (r.participant, r.method, r.instrument, r.item, r.score)
        for v in row[:4]:
            if _LINE_BREAK.search(v) or v != v.strip():
                raise DataError(
                    f"survey field {v!r} has a line break or surrounding whitespace and could "
                    "not be read back; clean it first"
                )
        (quoted if r.participant.startswith("#") else w).writerow(row)
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


# ----------------------------------------------------------------------------- synthetic data

# Synthetic means per (method, item), shaped after the qualitative findings of Sec. 5.1.
_SYN_ITEMS: tuple[str, ...] = (*SATISFACTION_ITEMS, *NASA_TLX_ITEMS)  # the order of the rows
_SYN_MEANS: dict[str, dict[str, float]] = {
    method: dict(zip(_SYN_ITEMS, means, strict=True))
    for method, means in (
        ("Direct", (4.3, 6.0, 4.6, 4.2, 6.1, 3.6, 5.8, 4.8, 4.6, 3.6, 2.2, 4.6, 2.6)),
        ("VLA", (2.0, 2.2, 2.4, 3.0, 2.6, 3.4, 3.6, 3.6, 1.7, 3.2, 5.6, 3.9, 5.3)),
        ("Assistron", (5.5, 5.1, 5.7, 5.6, 5.2, 5.4, 5.5, 3.0, 2.8, 3.0, 2.6, 3.4, 2.4)),
    )
}


def synthetic_survey(
    n_participants: int = 17, seed: int = 0, methods: Sequence[str] = DEFAULT_METHODS
) -> SurveyData:
    """Synthetic answers (participant offset + method/item mean + noise, rounded, clipped)."""
    methods = study_methods(methods)
    unknown = [m for m in methods if m not in _SYN_MEANS]
    if unknown:
        raise ConfigError(f"no synthetic means for methods {unknown}; use {list(_SYN_MEANS)}")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_participants):
        pid = f"P{i + 1:02d}"
        offset = rng.normal(0.0, 0.5)
        for m in methods:
            for inst, items in INSTRUMENTS.items():
                sign = 1.0 if HIGHER_IS_BETTER[inst] else -1.0
                for item in items:
                    x = _SYN_MEANS[m][item] + sign * offset + rng.normal(0.0, 0.8)
                    out.append(Response(pid, m, inst, item, int(np.clip(np.rint(x), *SCALE))))
    return SurveyData(tuple(out), tuple(methods))


# ----------------------------------------------------------------------------- analysis


def paired_scores(
    data: SurveyData, instrument: str, item: str, drop_incomplete: bool = False
) -> tuple[list[str], dict[str, NDArray[np.float64]]]:
    """Participants and ``{method: scores}`` aligned by participant for one item."""
    cells: dict[str, dict[str, int]] = {}
    for r in data.responses:
        if r.instrument == instrument and r.item == item:
            cells.setdefault(r.participant, {})[r.method] = r.score
    missing = {
        p: [m for m in data.methods if m not in got]
        for p, got in cells.items()
        if any(m not in got for m in data.methods)
    }
    if missing and not drop_incomplete:
        desc = "; ".join(f"{p}: {ms}" for p, ms in sorted(missing.items()))
        raise DataError(
            f"{instrument} item {item!r}: participants without an answer for every method "
            f"({desc}); add the answers or pass drop_incomplete=True"
        )
    parts = sorted(p for p in cells if p not in missing)
    return parts, {m: np.array([cells[p][m] for p in parts], dtype=float) for m in data.methods}


def analyze_survey(
    data: SurveyData,
    instruments: Sequence[str] = ("satisfaction", "nasa_tlx"),
    correction: str = "fdr_bh",
    alpha: float = 0.05,
    omnibus: str = "kruskal",
    zero_method: str = "wilcox",
    drop_incomplete: bool = False,
) -> SurveyAnalysis:
    """Per item: Kruskal-Wallis across methods, then pairwise Wilcoxon + BH (Sec. 5.1).

    The correction runs over the pairs of one item (the post-hoc family of that item's test).
    Items with no answers in ``data`` are skipped.
    """
    table: list[dict[str, Any]] = []
    comps: dict[tuple[str, str], stats.Comparison] = {}
    md: list[str] = []
    for inst in instruments:
        if inst not in INSTRUMENTS:
            raise ConfigError(f"unknown instrument {inst!r}; use one of {list(INSTRUMENTS)}")
        md.append(f"### {inst}\n")
        for item, label in INSTRUMENTS[inst].items():
            if not any(r.instrument == inst and r.item == item for r in data.responses):
                continue
            _, groups = paired_scores(data, inst, item, drop_incomplete)
            comp = stats.compare_methods(
                groups,
                posthoc="wilcoxon",
                correction=correction,
                alpha=alpha,
                omnibus=omnibus,  # type: ignore[arg-type]
                metric=f"{item} {label}" if item.startswith("Q") else label,
                zero_method=zero_method,
            )
            comps[(inst, item)] = comp
            md.append(comp.markdown)
            for row in comp.table:
                table.append(
                    dict(
                        instrument=inst,
                        item=item,
                        label=label,
                        higher_is_better=HIGHER_IS_BETTER[inst],
                        **row,
                    )
                )
    return SurveyAnalysis(table, "\n".join(md), comps)


# ----------------------------------------------------------------------------- plots


def plot_survey(
    data: SurveyData,
    instrument: str,
    path: str | Path | None = None,
    analysis: SurveyAnalysis | None = None,
    title: str | None = None,
    alpha: float = 0.05,
) -> Path:
    """Grouped box plots per item (methods side by side) with BH-significant brackets (PNG)."""
    if instrument not in INSTRUMENTS:
        raise ConfigError(f"unknown instrument {instrument!r}; use one of {list(INSTRUMENTS)}")
    items = [
        (it, lab)
        for it, lab in INSTRUMENTS[instrument].items()
        if any(r.instrument == instrument and r.item == it for r in data.responses)
    ]
    if not items:
        raise DataError(f"no {instrument} answers in the data; pass a survey that has them")
    if analysis is None:
        analysis = analyze_survey(data, (instrument,), alpha=alpha, drop_incomplete=True)
    out = default_path(path, f"survey_{instrument}.png")
    methods = data.methods
    k = len(methods)
    width = 0.8 / k
    fig = Figure(figsize=(max(7.0, 1.45 * len(items) + 1.5), 4.6), layout="constrained")
    ax = fig.add_subplot()
    for j, m in enumerate(methods):
        pos = [i + (j - (k - 1) / 2) * width for i in range(len(items))]
        vals = [paired_scores(data, instrument, it, True)[1][m] for it, _ in items]
        color = color_of(m, j)
        ax.boxplot(
            vals,
            positions=pos,
            widths=width * 0.85,
            patch_artist=True,
            boxprops=dict(facecolor=color, alpha=0.55, edgecolor=color),
            medianprops=dict(color="black"),
            whiskerprops=dict(color=color),
            capprops=dict(color=color),
            flierprops=dict(markeredgecolor=color, markersize=3),
        )
        ax.plot(
            pos, [float(np.mean(v)) for v in vals], "D", color=color, mec="black", ms=4, zorder=3
        )
    top = SCALE[1] + 0.4
    for i, (it, _) in enumerate(items):
        comp = analysis.comparisons.get((instrument, it))
        if comp is None:
            continue
        xs = {m: i + (j - (k - 1) / 2) * width for j, m in enumerate(methods)}
        significance_brackets(ax, xs, comp.pairs, y=top, step=0.45, alpha=alpha, fontsize=8)
    ax.set_xticks(range(len(items)))
    ticks = {"performance": "Performance\n(1 = perfect)"}
    ax.set_xticklabels(
        [f"{it}\n{lab}" if it.startswith("Q") else ticks.get(it, lab) for it, lab in items]
    )
    ax.set_ylim(0.5, top + 0.45 * k + 0.3)
    ax.set_yticks(range(SCALE[0], SCALE[1] + 1))
    better = "higher is better" if HIGHER_IS_BETTER[instrument] else "lower is better"
    name = "User satisfaction" if instrument == "satisfaction" else "NASA-TLX"
    ax.set_ylabel(f"score (1..7, {better})")
    ax.set_title(
        title or f"{name}: Wilcoxon signed-rank + BH (* p<.05, ** p<.01, *** p<.001)", fontsize=10
    )
    handles = [Patch(facecolor=color_of(m, j), alpha=0.55) for j, m in enumerate(methods)]
    handles.append(Line2D([], [], marker="D", color="grey", mec="black", ls="", ms=4))
    ax.legend(
        handles,
        [*methods, "mean"],
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        fontsize=8,
        frameon=False,
    )
    ax.grid(axis="y", alpha=0.3)
    fig.savefig(out, dpi=130)
    return out
