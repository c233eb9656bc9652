"""assistron.experiments.records: a sweep kept in the repository, resumed from it."""

import gzip
import json

import pytest

from assistron.assembly.system import Models
from assistron.errors import ConfigError, DataError
from assistron.experiments import harness, records
from assistron.experiments.harness import specs_for
from assistron.experiments.sweep import run_sweep
from assistron.users.profiles import profile


def _specs(**variant):
    users = [profile("expert"), profile("novice")]
    return specs_for(["direct"], users, 0, ("open_drawer",), time_limit_s=3.0, **variant)


def test_a_record_is_the_whole_result_and_the_same_bytes_each_time(tmp_path):
    result = {"key": "k", "timeline": {"t": [0.0, 0.067]}, "chunks": [[[0.1]]]}
    records.write(tmp_path, "k", result)
    path = records.record_path(tmp_path, "k")
    first = path.read_bytes()
    records.write(tmp_path, "k", result)
    assert path.read_bytes() == first  # no timestamp inside: re-recording changes nothing
    assert records.read(path) == result and records.recorded(tmp_path) == {"k"}


def test_a_fresh_out_folder_resumes_from_the_record_without_running(tmp_path, monkeypatch):
    record, out = tmp_path / "record", tmp_path / "out"
    specs = _specs()
    first = run_sweep(specs, Models(), out, progress=False, in_process=True, record=record)
    assert records.recorded(record) == {s.key for s in specs}
    # a fresh clone: the out folder is gone, the record is committed; nothing may run again
    monkeypatch.setattr(harness, "run_episode", lambda *a, **k: pytest.fail("an episode ran"))
    again = run_sweep(
        specs, Models(), tmp_path / "fresh", progress=False, in_process=True, record=record
    )
    assert sorted(again, key=lambda r: r["key"]) == sorted(first, key=lambda r: r["key"])
    log = json.loads((record / "sweep.json").read_text())["runs"]
    assert [r["phase"] for r in log] == ["start", "end", "start", "end"]
    assert log[0]["load_average"] and log[-1]["episodes_recorded"] == 2


def test_a_record_of_another_variant_is_refused_naming_what_differs(tmp_path):
    record = tmp_path / "record"
    run_sweep(
        _specs()[:1], Models(), tmp_path / "a", progress=False, in_process=True, record=record
    )
    with pytest.raises(ConfigError, match=r"sigma_u_var: recorded 5e-05, now 0\.001"):
        run_sweep(
            _specs(sigma_u_var=0.001)[:1],
            Models(),
            tmp_path / "b",
            progress=False,
            in_process=True,
            record=record,
        )


def test_a_damaged_record_names_the_file_and_the_fix(tmp_path):
    path = records.record_path(tmp_path, "k")
    path.parent.mkdir(parents=True)
    path.write_bytes(gzip.compress(b"{not json")[:-4])
    with pytest.raises(DataError, match="delete it and rerun"):
        records.read(path)
