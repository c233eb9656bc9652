"""Fuzzing the survey CSV reader (``assistron.experiments.surveys``).

Properties: (1) any valid survey, written in any legal CSV dialect (quoting, ``\\n``/``\\r\\n``/
``\\r`` line ends, comments, blank lines, a byte-order mark, extra and reordered columns), parses
back to exactly its answers with the right line numbers, and ``write_survey_csv`` round-trips any
valid survey; (2) any text or bytes either raise :class:`SurveyError` (a ``ConfigError``) whose
message names a line or the header, or parse to answers that are each valid, unique, and read
from the line they name.
"""

from __future__ import annotations

import csv
import io
import re
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistron.errors import ConfigError
from assistron.experiments import surveys as sv

TRIED: Counter[str] = Counter()
"""Inputs tried per property (read by ``benchmarks/fuzz.py``)."""

FUZZ = settings(settings.get_profile("assistron-fuzz"))
ITEMS = [(inst, item) for inst, items in sv.INSTRUMENTS.items() for item in items]
LINE_END = re.compile(r"\r\n|\r|\n")

# Participant ids: anything printable on one line without surrounding whitespace (commas,
# quotes, '#', non-ASCII and odd Unicode separators included).
PARTICIPANT = st.text(
    st.characters(exclude_categories=("Cs",), exclude_characters="\r\n"), min_size=1, max_size=8
).filter(lambda s: s == s.strip() and s != "")


@st.composite
def surveys(draw: st.DrawFn) -> sv.SurveyData:
    """A valid survey: unique (participant, method, instrument, item), scores 1..7."""
    parts = draw(st.lists(PARTICIPANT, min_size=1, max_size=4, unique=True))
    cells = draw(
        st.lists(
            st.tuples(
                st.sampled_from(parts), st.sampled_from(sv.DEFAULT_METHODS), st.sampled_from(ITEMS)
            ),
            max_size=25,
            unique=True,
        )
    )
    scores = draw(st.lists(st.integers(*sv.SCALE), min_size=len(cells), max_size=len(cells)))
    return sv.SurveyData(
        tuple(
            sv.Response(p, m, inst, item, s)
            for (p, m, (inst, item)), s in zip(cells, scores, strict=True)
        )
    )


@st.composite
def written(draw: st.DrawFn) -> tuple[str, sv.SurveyData, list[int]]:
    """(text, survey, line of each answer): a survey written in a random legal dialect."""
    data = draw(surveys())
    extra = draw(st.lists(st.sampled_from(["comment", "note", "x"]), max_size=2, unique=True))
    cols = draw(st.permutations([*sv.COLUMNS, *extra]))
    quoting = draw(st.sampled_from([csv.QUOTE_MINIMAL, csv.QUOTE_ALL, csv.QUOTE_NONNUMERIC]))
    end = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    lines: list[str] = []

    def row(values: list[object], quote_all: bool = False) -> str:
        buf = io.StringIO()
        q = csv.QUOTE_ALL if quote_all else quoting
        csv.writer(buf, quoting=q, lineterminator="").writerow(values)
        return buf.getvalue()

    def filler() -> None:
        for _ in range(draw(st.integers(0, 2))):
            lines.append(draw(st.sampled_from(["", "   ", "# a comment", "  # indented, comment"])))

    filler()
    lines.append(row([f" {c} " if draw(st.booleans()) else c for c in cols]))
    at = []
    for r in data.responses:
        filler()
        values = {
            **dict(
                zip(
                    sv.COLUMNS,
                    (r.participant, r.method, r.instrument, r.item, r.score),
                    strict=True,
                )
            ),
            **{c: draw(st.sampled_from(["", "ok", "a,b", '"q"'])) for c in extra},
        }
        # a first field starting with '#' must be quoted, or the line is a comment
        lines.append(row([values[c] for c in cols], quote_all=str(values[cols[0]])[:1] == "#"))
        at.append(len(lines))
    filler()
    bom = "\ufeff" if draw(st.booleans()) else ""
    return bom + end.join(lines) + (end if draw(st.booleans()) else ""), data, at


def same(a: sv.SurveyData, b: sv.SurveyData) -> bool:
    key = [(r.participant, r.method, r.instrument, r.item, r.score) for r in a.responses]
    return key == [(r.participant, r.method, r.instrument, r.item, r.score) for r in b.responses]


def check_parse(text: str, source: str = "<string>") -> sv.SurveyData | None:
    """Parse ``text``: a SurveyError naming a line or the header, or only valid answers."""
    try:
        data = sv.parse_survey_csv(text, source=source)
    except sv.SurveyError as exc:
        check_error(exc, source)
        return None
    check_data(data, LINE_END.split(text.removeprefix("\ufeff")))
    return data


def check_error(exc: sv.SurveyError, source: str) -> None:
    assert isinstance(exc, ConfigError)
    msg = str(exc)
    assert msg.startswith(source)
    assert re.search(r"line \d+|no header|header line", msg), msg


def check_data(data: sv.SurveyData, lines: list[str]) -> None:
    seen = set()
    for r in data.responses:
        assert r.method in sv.DEFAULT_METHODS and r.item in sv.INSTRUMENTS[r.instrument]
        assert type(r.score) is int and sv.SCALE[0] <= r.score <= sv.SCALE[1]
        assert r.participant and r.participant == r.participant.strip()
        key = (r.participant, r.method, r.instrument, r.item)
        assert key not in seen
        seen.add(key)
        line = lines[r.line - 1]  # the line it names holds its fields
        assert not line.lstrip().startswith("#")
        fields = [f.strip() for f in next(csv.reader([line]))]
        for v in (r.participant, r.instrument, r.item):
            assert v in fields, (v, fields)
        # the method as written: the study's name, in any case or as the CLI spells it
        assert any(sv.study_method(f, sv.DEFAULT_METHODS) == r.method for f in fields), fields
        # the score as written: ASCII digits with an optional sign ('05' and '+5' are 5)
        assert any(re.fullmatch(r"[+-]?[0-9]+", f) and int(f) == r.score for f in fields)


@FUZZ
@given(case=written())
def test_valid_surveys_parse_back_exactly(case) -> None:
    TRIED["valid_dialects"] += 1
    text, data, at = case
    got = sv.parse_survey_csv(text)
    assert same(got, data)
    assert [r.line for r in got.responses] == at


@FUZZ
@given(data=surveys(), comment=st.text(max_size=30))
def test_write_then_load_round_trips(tmp_path_factory, data, comment) -> None:
    TRIED["round_trip"] += 1
    p = sv.write_survey_csv(data, tmp_path_factory.mktemp("s") / "s.csv", comment=comment)
    assert same(sv.load_survey(p), data)


# Text from the pieces a survey file is made of, plus the characters that break parsers.
PIECES = st.sampled_from(
    [
        *sv.COLUMNS,
        *sv.DEFAULT_METHODS,
        *sv.INSTRUMENTS,
        *(i for _, i in ITEMS),
        "1",
        "5",
        "7",
        "8",
        "0",
        "-1",
        "4.5",
        "05",
        "+3",
        "0_5",
        "\u0665",
        ",",
        ",",
        ",",
        '"',
        '""',
        "\n",
        "\n",
        "\r\n",
        "\r",
        "#",
        " ",
        "\t",
        "\x00",
        "\x0b",
        "\x0c",
        "\x1c",
        "\u2028",
        "\x85",
        "\ufeff",
        "vla",
        "direct",
        "Direct joystick",
        "ASSISTRON",
        "P1",
        "P2",
        "participant,method,instrument,item,score\n",
    ]
)


@FUZZ
@given(text=st.lists(PIECES | st.text(max_size=3), max_size=60).map("".join))
def test_any_text_is_rejected_or_valid(text) -> None:
    TRIED["any_text"] += 1
    check_parse(text)


@st.composite
def mutated_example(draw: st.DrawFn) -> str:
    lines = sv.EXAMPLE_CSV.read_text().split("\n")[:40]
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "dup", "edit", "swap"]))
        if op == "delete":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        else:
            ln = lines[i]
            k = draw(st.integers(0, len(ln)))
            lines[i] = ln[:k] + draw(PIECES) + ln[k + draw(st.integers(0, 3)) :]
        if not lines:
            break
    return "\n".join(lines)


@FUZZ
@given(text=mutated_example())
def test_mutated_example_file(text) -> None:
    TRIED["mutated_example"] += 1
    check_parse(text)


@FUZZ
@given(data=st.binary(max_size=300))
def test_load_random_bytes(tmp_path_factory, data) -> None:
    TRIED["random_bytes"] += 1
    p = tmp_path_factory.mktemp("s") / "s.csv"
    p.write_bytes(data)
    try:
        got = sv.load_survey(p)
    except sv.SurveyError as exc:
        check_error(exc, str(p))
        return
    check_data(got, LINE_END.split(data.decode("utf-8-sig")))


HEADER = "participant,method,instrument,item,score\n"


@pytest.mark.parametrize(
    ("text", "msg"),
    [
        (HEADER + 'P1,"Direct\nx",satisfaction,Q1,5\n', r"line 2: not a valid CSV record"),
        (HEADER + "P1," + "x" * 200_000 + ",satisfaction,Q1,5\n", r"line 2: .*field larger"),
        (
            "participant,method,instrument,item,score,score\nP1,VLA,satisfaction,Q1,9,5\n",
            r"column\(s\) \['score'\] appear more than once",
        ),
        (HEADER + "P1,VLA,satisfaction,Q1,\u0665\n", "non-integer answer"),
        (HEADER + "P1,VLA,satisfaction,Q1,0_5\n", "non-integer answer"),
        (HEADER + "P1,VLA,satisfaction,Q1,5\x0bP2,VLA,satisfaction,Q1,5\n", "line 2: 9 fields"),
    ],
)
def test_findings_are_clear_errors(text, msg) -> None:
    """Inputs that escaped as other exceptions or parsed silently wrong before the fixes."""
    with pytest.raises(sv.SurveyError, match=msg):
        sv.parse_survey_csv(text)


def test_findings_bom_and_undecodable_file(tmp_path: Path) -> None:
    p = tmp_path / "excel.csv"
    p.write_bytes(("\ufeff" + HEADER + "P1,VLA,satisfaction,Q1,5\r\n").encode())
    assert sv.load_survey(p).responses[0].score == 5  # Excel's "CSV UTF-8" writes a BOM
    p.write_bytes(HEADER.encode() + b"P1,VLA,satisfaction,Q1,5\xff\n")
    with pytest.raises(sv.SurveyError, match=r"excel.csv line 2: not UTF-8"):
        sv.load_survey(p)
