"""Tests of assistron.experiments.surveys (Appendix questionnaires, Sec. 5.1 analysis)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from assistron.experiments import surveys as sv

HEADER = "participant,method,instrument,item,score\n"


def test_example_file_is_the_documented_synthetic_data():
    text = sv.EXAMPLE_CSV.read_text()
    assert text.startswith("# SYNTHETIC EXAMPLE DATA")
    data = sv.load_survey(sv.EXAMPLE_CSV)
    assert len(data.responses) == 17 * 3 * (7 + 6)
    assert {r.participant for r in data.responses} == {f"P{i:02d}" for i in range(1, 18)}
    assert {r.method for r in data.responses} == {"Direct", "VLA", "Assistron"}
    syn = sv.synthetic_survey(17, seed=0)
    key = lambda r: (r.participant, r.method, r.instrument, r.item, r.score)  # noqa: E731
    assert [key(r) for r in data.responses] == [key(r) for r in syn.responses]
    assert data.responses[0].line == 4  # 2 comment lines + header


def test_roundtrip(tmp_path):
    syn = sv.synthetic_survey(5, seed=3)
    p = sv.write_survey_csv(syn, tmp_path / "s.csv", comment="synthetic")
    back = sv.load_survey(p)
    assert [r.score for r in back.responses] == [r.score for r in syn.responses]


@pytest.mark.parametrize(
    "rows, match",
    [
        ("P1,Direkt,satisfaction,Q1,5\n", r"line 2: unknown method 'Direkt'; use one of"),
        ("P1,VLA,satisfaction,Q1,8\n", r"line 2: answer 8 out of range; use 1\.\.7"),
        ("P1,VLA,satisfaction,Q1,0\n", r"line 2: answer 0 out of range"),
        ("P1,VLA,satisfaction,Q1,4.5\n", r"line 2: non-integer answer '4.5'"),
        ("P1,VLA,satisfaction,Q8,4\n", r"line 2: unknown satisfaction item 'Q8'"),
        ("P1,VLA,tlx,mental,4\n", r"line 2: unknown instrument 'tlx'"),
        ("P1,VLA,nasa_tlx,mental,\n", r"line 2: empty 'score'"),
        (
            "P1,VLA,nasa_tlx,mental,3\nP1,VLA,nasa_tlx,mental,4\n",
            r"line 3: duplicate answer .*'P1'.*'VLA'.*'mental' \(first on line 2\); keep only one",
        ),
        ("P1,VLA,nasa_tlx,mental\n", r"line 2: 4 fields, header has 5"),
    ],
)
def test_validation_messages(rows, match):
    with pytest.raises(sv.SurveyError, match=match):
        sv.parse_survey_csv(HEADER + rows)


def test_missing_columns_and_all_errors_collected():
    with pytest.raises(sv.SurveyError, match=r"missing column\(s\) \['score'\]"):
        sv.parse_survey_csv("participant,method,instrument,item\nP1,VLA,satisfaction,Q1\n")
    with pytest.raises(sv.SurveyError, match="no header"):
        sv.parse_survey_csv("# only a comment\n")
    bad = HEADER + "P1,VLA,satisfaction,Q1,9\n# note\nP1,Foo,satisfaction,Q2,3\n"
    with pytest.raises(sv.SurveyError) as exc:
        sv.parse_survey_csv(bad)
    msg = str(exc.value)
    assert "2 problem(s)" in msg and "line 2:" in msg and "line 4:" in msg


def test_custom_methods_and_extra_columns():
    text = "participant,method,instrument,item,score,comment\nP1,Posterior,nasa_tlx,effort,2,ok\n"
    data = sv.parse_survey_csv(text, methods=("Direct", "Posterior"))
    assert data.responses[0].method == "Posterior" and data.methods == ("Direct", "Posterior")


def test_analysis_matches_scipy_and_bh():
    data = sv.load_survey(sv.EXAMPLE_CSV)
    res = sv.analyze_survey(data)
    assert len(res.table) == 13 * 3
    _, groups = sv.paired_scores(data, "nasa_tlx", "physical")
    rows = [r for r in res.table if r["item"] == "physical"]
    assert rows[0]["omnibus_p"] == pytest.approx(sps.kruskal(*groups.values()).pvalue)
    raw = [
        sps.wilcoxon(groups[a], groups[b]).pvalue
        for a, b in (("Direct", "VLA"), ("Direct", "Assistron"), ("VLA", "Assistron"))
    ]
    np.testing.assert_allclose([r["pvalue"] for r in rows], raw)
    np.testing.assert_allclose(
        [r["pvalue_adj"] for r in rows], multipletests(raw, method="fdr_bh")[1]
    )
    assert rows[0]["higher_is_better"] is False and rows[0]["label"] == "Physical"
    assert "### satisfaction" in res.markdown and "**Q1 Quick**" in res.markdown
    # the synthetic data follow the paper's direction: Assistron less physical demand than Direct
    da = next(r for r in rows if r["comparison"] == "Direct vs Assistron")
    assert da["median_a"] > da["median_b"] and da["reject"]


def test_incomplete_participants():
    text = (
        HEADER
        + "".join(
            f"P{i},{m},satisfaction,Q1,{(i + j) % 7 + 1}\n"
            for i in range(6)
            for j, m in enumerate(("Direct", "VLA", "Assistron"))
        )
        + "P9,Direct,satisfaction,Q1,3\n"
    )
    data = sv.parse_survey_csv(text)
    with pytest.raises(ValueError, match=r"P9: \['VLA', 'Assistron'\].*drop_incomplete=True"):
        sv.analyze_survey(data)
    res = sv.analyze_survey(data, drop_incomplete=True)
    assert len(res.table) == 3 and {r["item"] for r in res.table} == {"Q1"}


def test_plots(tmp_path):
    import matplotlib.image as mpimg

    data = sv.load_survey(sv.EXAMPLE_CSV)
    for inst in ("satisfaction", "nasa_tlx"):
        p = sv.plot_survey(data, inst, tmp_path / f"{inst}.png")
        assert p.exists() and p.stat().st_size > 20_000
        img = mpimg.imread(p)
        assert img.shape[0] > 400 and img.shape[1] > 900 and img[..., :3].std() > 0.05
    with pytest.raises(ValueError, match="unknown instrument"):
        sv.plot_survey(data, "sus", tmp_path / "x.png")


def test_reader_fixes_found_by_fuzzing(tmp_path):
    """tests/fuzz/test_fuzz_survey_csv.py found these: each escaped as another exception, lost
    data, or shifted line numbers."""
    from assistron.errors import MissingFileError, UserError

    # a '#' participant was written unquoted and read back as a comment (the answer was lost)
    data = sv.SurveyData((sv.Response("#7", "VLA", "nasa_tlx", "effort", 3),))
    back = sv.load_survey(sv.write_survey_csv(data, tmp_path / "hash.csv"))
    assert [(r.participant, r.score) for r in back.responses] == [("#7", 3)]
    with pytest.raises(ValueError, match="line break"):
        bad = sv.SurveyData((sv.Response("P\n1", "VLA", "nasa_tlx", "effort", 3),))
        sv.write_survey_csv(bad, tmp_path / "nl.csv")
    # a quoted field across lines: zip(strict=True) ValueError before, now a line error
    with pytest.raises(sv.SurveyError, match=r"line 2: not a valid CSV record"):
        sv.parse_survey_csv(HEADER + 'P1,"VLA\n",satisfaction,Q1,5\n')
    # \x0b / \u2028 are not line ends for an editor (str.splitlines treats them as such)
    with pytest.raises(sv.SurveyError, match=r"line 2: 9 fields") as exc:
        sv.parse_survey_csv(HEADER + "P1,VLA,satisfaction,Q1,5\u2028P2,VLA,satisfaction,Q1,5\n")
    assert "line 3" not in str(exc.value)
    with pytest.raises(sv.SurveyError, match=r"appear more than once"):
        sv.parse_survey_csv(
            "participant,method,instrument,item,score,item\nP1,VLA,nasa_tlx,x,3,Q1\n"
        )
    with pytest.raises(MissingFileError, match="no survey file"):
        sv.load_survey(tmp_path / "none.csv")
    assert issubclass(sv.SurveyError, UserError) and issubclass(sv.SurveyError, ValueError)


def test_methods_are_accepted_as_the_cli_spells_them():
    """One name per method everywhere: the CSV may say vla / VLA / direct / Direct joystick."""
    text = "participant,method,instrument,item,score\n" + "".join(
        f"P1,{m},satisfaction,Q1,{i + 3}\n" for i, m in enumerate(("direct", "vla", "ASSISTRON"))
    )
    data = sv.parse_survey_csv(text)
    assert [r.method for r in data.responses] == ["Direct", "VLA", "Assistron"]
    assert sv.study_method("Direct joystick", sv.DEFAULT_METHODS) == "Direct"
    assert sv.study_method("teleport", sv.DEFAULT_METHODS) is None


def test_the_study_methods_may_be_named_as_the_cli_spells_them():
    """The methods argument resolves through the same registry as the CSV values."""
    text = "participant,method,instrument,item,score\nP1,Direct,satisfaction,Q1,4\n"
    data = sv.parse_survey_csv(text, methods=("direct", "assistron"))
    assert data.methods == ("Direct", "Assistron") and data.responses[0].method == "Direct"
    assert sv.study_methods(["vla", "Direct joystick", "ASSISTRON", "teleport"]) == (
        "VLA",
        "Direct",
        "Assistron",
        "teleport",
    )
    assert sv.synthetic_survey(3, methods=("direct", "vla")) == sv.synthetic_survey(
        3, methods=("Direct", "VLA")
    )
    with pytest.raises(sv.SurveyError, match=r"unknown method 'vla'; use one of \['Direct'\]"):
        sv.parse_survey_csv(text + "P1,vla,satisfaction,Q2,4\n", methods=("direct",))
