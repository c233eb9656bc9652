"""Long fuzzing run of every parser of outside input: hypothesis (many examples) + atheris.

Parsers: the gamepad TOML map (``assistron.teleop.mapping.load_gamepad_map``), the survey CSV
reader (``assistron.experiments.surveys.parse_survey_csv`` / ``load_survey``) and checkpoint
loading (``EmbeddedPolicy.load`` / ``load_checkpoint``, ``InteractionDetector.load``,
``load_net_state``, ``load_imagenet_weights``). The properties are those of ``tests/fuzz`` (CI
runs them with 200 examples each):

1. **hypothesis**: ``tests/fuzz/test_fuzz_<parser>.py`` in a pytest subprocess with
   ``ASSISTRON_FUZZ_EXAMPLES`` raised (``--examples-*``); inputs tried are counted per property.
2. **atheris** (libFuzzer, coverage-guided, byte level), ``--atheris-seconds`` per target, each in
   its own process: ``toml`` (bytes -> file -> ``load_gamepad_map``), ``csv`` (bytes ->
   ``load_survey`` and, decoded, ``parse_survey_csv``), ``checkpoint`` (the bytes of a tiny
   embedded-policy checkpoint, mutated by libFuzzer -> ``EmbeddedPolicy.load``). An input is a
   finding when it raises anything but the documented error, when an accepted result breaks
   the invariants of ``tests/fuzz``, or when libFuzzer sees a crash or a timeout.
3. **findings**: every problem found and fixed in this work, replayed against the parsers
   before the fixes (``--baseline-rev``, extracted with ``git archive`` into a temporary folder)
   and now, so ``before``/``after`` show what each input did.

Writes ``benchmarks/results/fuzz.json``. Run (about 10 minutes on 2 cores)::

    nice -n 10 .venv/bin/python benchmarks/fuzz.py
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "fuzz.json"
SCRATCH = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path(tempfile.gettempdir())
TESTS = {
    "gamepad_map": "tests/fuzz/test_fuzz_gamepad_map.py",
    "survey_csv": "tests/fuzz/test_fuzz_survey_csv.py",
    "checkpoint": "tests/fuzz/test_fuzz_checkpoint.py",
}


# ---------------------------------------------------------------------------- 1. hypothesis


def hypothesis_run(parser: str, examples: int) -> dict[str, Any]:
    report = Path(tempfile.mkstemp(suffix=".json")[1])
    env = {
        **os.environ,
        "ASSISTRON_FUZZ_EXAMPLES": str(examples),
        "ASSISTRON_FUZZ_REPORT": str(report),
        "OMP_NUM_THREADS": "1",
    }
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", TESTS[parser]],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - t0
    data = json.loads(report.read_text()) if report.stat().st_size else {}
    report.unlink()
    tried = next(iter(data.get("tried", {}).values()), {})
    return {
        "examples_setting": examples,
        "wall_s": round(wall, 1),
        "pytest_exit": proc.returncode,
        "inputs_tried": sum(tried.values()),
        "inputs_per_property": tried,
        "tests": {k.split("::")[-1]: v for k, v in data.get("outcomes", {}).items()},
        "pytest_tail": proc.stdout.splitlines()[-3:],
    }


# ---------------------------------------------------------------------------- 2. atheris


class Harness:
    """Counts inputs and records findings (deduplicated by exception type and location)."""

    def __init__(self, report: Path, target: str) -> None:
        self.report, self.target = report, target
        self.inputs = 0
        self.accepted = 0
        self.findings: dict[str, dict[str, Any]] = {}
        self.last_dump = 0.0
        self.inputs_dir = SCRATCH / f"assistron_fuzz_findings_{target}"
        self.inputs_dir.mkdir(exist_ok=True)

    def finding(self, data: bytes, exc: BaseException | str) -> None:
        if isinstance(exc, BaseException):
            tb = traceback.extract_tb(exc.__traceback__)
            where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
            key, msg = f"{type(exc).__name__} at {where}", str(exc)[:500]
        else:
            key, msg = exc, exc
        f = self.findings.setdefault(key, {"count": 0, "message": msg})
        f["count"] += 1
        if f["count"] == 1:
            sha = hashlib.sha1(data).hexdigest()[:16]
            (self.inputs_dir / sha).write_bytes(data)
            f["input"] = str(self.inputs_dir / sha)
            f["input_head"] = repr(data[:120])

    def tick(self, force: bool = False) -> None:
        self.inputs += 1
        now = time.monotonic()
        if force or now - self.last_dump > 2.0:
            self.last_dump = now
            tmp = self.report.with_suffix(".tmp")
            tmp.write_text(
                json.dumps(
                    {"inputs": self.inputs, "accepted": self.accepted, "findings": self.findings}
                )
            )
            os.replace(tmp, self.report)


def _test_module(name: str) -> Any:
    """A tests/fuzz module (its invariant checks), with the conftest profile registered."""
    import importlib.util

    for mod_name, path in (("fuzz_conftest", "tests/fuzz/conftest.py"), (name, TESTS[name])):
        spec = importlib.util.spec_from_file_location(mod_name, ROOT / path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    return mod


def atheris_child(target: str, seconds: int, report: Path) -> None:
    import atheris

    h = Harness(report, target)
    corpus = SCRATCH / f"assistron_fuzz_corpus_{target}"
    corpus.mkdir(exist_ok=True)
    scratch = SCRATCH / f"assistron_fuzz_input_{target}_{os.getpid()}"
    max_len = 4096
    if target == "toml":
        with atheris.instrument_imports(include=["tomllib", "assistron.teleop.mapping"]):
            import tomllib  # noqa: F401

            from assistron.teleop import mapping as M
        checks = _test_module("gamepad_map")
        (corpus / "default.toml").write_bytes(M.default_map_path().read_bytes())
        (corpus / "small.toml").write_bytes(b'name = "x"\n[axes]\nleft_x = 3\nleft_y = 0\n')

        def one(data: bytes) -> None:
            scratch.write_bytes(data)
            try:
                m = M.load_gamepad_map(scratch)
            except M.GamepadMapError as exc:
                if str(scratch) not in str(exc):
                    h.finding(data, "GamepadMapError without the file name")
            except Exception as exc:
                h.finding(data, exc)
            else:
                h.accepted += 1
                try:
                    checks.check_map(m)
                except Exception as exc:
                    h.finding(data, exc)
            h.tick()

    elif target == "csv":
        with atheris.instrument_imports(include=["assistron.experiments.surveys"]):
            from assistron.experiments import surveys as sv
        checks = _test_module("survey_csv")
        head = "\n".join(sv.EXAMPLE_CSV.read_text().splitlines()[:30]).encode()
        (corpus / "example.csv").write_bytes(head)
        (corpus / "bom.csv").write_bytes(
            b"\xef\xbb\xbfparticipant,method,instrument,item,score\r\n"
            b'"P1",VLA,nasa_tlx,effort,3\r\n'
        )

        def one(data: bytes) -> None:
            scratch.write_bytes(data)
            try:
                got = sv.load_survey(scratch)
            except sv.SurveyError as exc:
                if not str(exc).startswith(str(scratch)):
                    h.finding(data, "SurveyError without the file name")
            except Exception as exc:
                h.finding(data, exc)
            else:
                h.accepted += 1
                try:
                    checks.check_data(got, checks.LINE_END.split(data.decode("utf-8-sig")))
                except Exception as exc:
                    h.finding(data, exc)
            try:
                checks.check_parse(data.decode("utf-8", "replace"))
            except Exception as exc:
                h.finding(data, exc)
            h.tick()

    else:  # checkpoint
        import torch

        torch.set_num_threads(1)
        with atheris.instrument_imports(include=["assistron.policies.embedded.policy"]):
            from assistron.policies.embedded import policy as P
        from assistron.errors import ConfigError

        checks = _test_module("checkpoint")
        seed = checks.tiny_policy().save(SCRATCH / "assistron_fuzz_seed.pt")
        raw = seed.read_bytes()
        (corpus / "tiny.pt").write_bytes(raw)
        want = torch.load(seed, weights_only=True)
        max_len = len(raw) + 4096

        def one(data: bytes) -> None:
            scratch.write_bytes(data)
            try:
                policy = P.EmbeddedPolicy.load(scratch)
            except ConfigError as exc:
                if str(scratch) not in str(exc):
                    h.finding(data, "ConfigError without the file name")
            except Exception as exc:
                h.finding(data, exc)
            else:
                h.accepted += 1
                try:  # bytes that load must hold exactly the seed checkpoint
                    checks.assert_tensors_equal(policy.model.state_dict(), want["model"])
                except Exception:
                    h.finding(data, "a mutated file loaded as a different model")
            h.tick()

    argv = [
        sys.argv[0],
        f"-max_total_time={seconds}",
        "-timeout=30",
        "-rss_limit_mb=6144",
        f"-max_len={max_len}",
        "-print_final_stats=1",
        str(corpus),
    ]
    atheris.Setup(argv, one)
    atheris.Fuzz()


def atheris_run(target: str, seconds: int) -> dict[str, Any]:
    report = SCRATCH / f"assistron_fuzz_report_{target}.json"
    report.unlink(missing_ok=True)
    cmd = [
        sys.executable,
        __file__,
        "--atheris-child",
        target,
        "--seconds",
        str(seconds),
        "--report",
        str(report),
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd,
        cwd=ROOT,
        capture_output=True,
        text=True,
        errors="replace",
        check=False,
        timeout=seconds + 600,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    wall = time.perf_counter() - t0
    data = json.loads(report.read_text()) if report.exists() else {}
    err = proc.stderr
    done = re.findall(r"Done (\d+) runs in (\d+) second", err)
    cov = re.findall(r"cov: (\d+) ft: (\d+) corp: (\d+)", err)
    crash = [
        ln
        for ln in err.splitlines()
        if "ERROR: libFuzzer" in ln
        or "ALARM" in ln
        or "==ERROR" in ln
        or "Uncaught Python exception" in ln
    ]
    findings = data.get("findings", {})
    if crash:
        findings["libFuzzer: " + crash[0][:200]] = {"count": 1, "message": "\n".join(crash[:5])}
    return {
        "seconds": seconds,
        "wall_s": round(wall, 1),
        "exit": proc.returncode,
        "inputs_tried": int(done[-1][0]) if done else data.get("inputs", 0),
        "inputs_counted_by_harness": data.get("inputs", 0),
        "accepted": data.get("accepted", 0),
        "coverage_edges_features_corpus": [int(x) for x in cov[-1]] if cov else None,
        "findings": findings,
        "stderr_tail": [ln for ln in err.splitlines() if ln.startswith(("#", "Done", "stat"))][-4:],
    }


# ---------------------------------------------------------------------------- 3. findings

# Each finding: parser, what was wrong, a reproducer that sets ``result`` (run in a child with
# the old or the new sources first on sys.path), the fix and the test that pins it.
FINDINGS: list[dict[str, str]] = [
    {
        "id": "map-utf8",
        "parser": "gamepad_map",
        "what": "a non-UTF-8 file escaped as UnicodeDecodeError",
        "code": "p=tmp/'m.toml'; p.write_bytes(b'name = \"\\xff\"\\n'); "
        "result=M.load_gamepad_map(p)",
        "test": "tests/fuzz/test_fuzz_gamepad_map.py::test_findings_are_clear_errors",
    },
    {
        "id": "map-nesting",
        "parser": "gamepad_map",
        "what": "deeply nested arrays escaped as RecursionError",
        "code": "p=tmp/'m.toml'; p.write_text('a = '+'['*3000+']'*3000); "
        "result=M.load_gamepad_map(p)",
        "test": "tests/fuzz/test_fuzz_gamepad_map.py::test_findings_are_clear_errors",
    },
    {
        "id": "map-bigint",
        "parser": "gamepad_map",
        "what": "a 400-digit integer for a float key escaped as OverflowError",
        "code": "p=tmp/'m.toml'; p.write_text('deadzone = 1'+'0'*400); "
        "result=M.load_gamepad_map(p)",
        "test": "tests/teleop/test_teleop_mapping.py::test_map_file_fixes_found_by_fuzzing",
    },
    {
        "id": "map-inexact-int",
        "parser": "gamepad_map",
        "what": "an integer beyond 2**53 for a float key (trigger_rest = 9007199254740993) "
        "loaded silently rounded",
        "code": "p=tmp/'m.toml'; p.write_text('trigger_rest = 9007199254740993'); "
        "result=M.load_gamepad_map(p).trigger_rest",
        "test": "tests/fuzz/test_fuzz_gamepad_map.py::test_findings_are_clear_errors",
    },
    {
        "id": "map-speed-overflow",
        "parser": "gamepad_map",
        "what": "max_linear_speed = 1e308 "
        "loaded; a full stick then gave a zero twist (overflow in the norm clip)",
        "code": "p=tmp/'m.toml'; p.write_text('max_linear_speed = 1e308'); g=M.load_gamepad_map(p);"
        " result=M.twist_from_axes(*M.axes_from_controls(left=(1.0, 0.0), gmap=g), g)[0].tolist()",
        "test": "tests/teleop/test_teleop_mapping.py::test_map_file_fixes_found_by_fuzzing",
    },
    {
        "id": "map-trigger-span",
        "parser": "gamepad_map",
        "what": "trigger_rest/full = -/+1e308 loaded; the released pad then read as NaN",
        "code": "p=tmp/'m.toml'; p.write_text("
        "'trigger_rest = -1e308\\ntrigger_full = 1e308'); g=M.load_gamepad_map(p); "
        "result=M.axes_from_controls(gmap=g)[0]",
        "test": "tests/teleop/test_teleop_mapping.py::test_map_file_fixes_found_by_fuzzing",
    },
    {
        "id": "map-missing",
        "parser": "gamepad_map",
        "what": "a missing file / a folder: "
        "FileNotFoundError / IsADirectoryError, not UserErrors (CLI traceback)",
        "code": "result=M.load_gamepad_map(tmp)",
        "test": "tests/teleop/test_teleop_mapping.py::test_map_file_fixes_found_by_fuzzing",
    },
    {
        "id": "csv-multiline-quote",
        "parser": "survey_csv",
        "what": "a quoted field spanning "
        "lines escaped as ValueError('zip() argument 2 is shorter than argument 1')",
        "code": "result=sv.parse_survey_csv(H+'P1,\"VLA\\nx\",satisfaction,Q1,5\\n')",
        "test": "tests/fuzz/test_fuzz_survey_csv.py::test_findings_are_clear_errors",
    },
    {
        "id": "csv-field-limit",
        "parser": "survey_csv",
        "what": "a field over 131072 characters escaped as _csv.Error",
        "code": "result=sv.parse_survey_csv(H+'P1,'+'x'*200000+',satisfaction,Q1,5\\n')",
        "test": "tests/fuzz/test_fuzz_survey_csv.py::test_findings_are_clear_errors",
    },
    {
        "id": "csv-duplicate-column",
        "parser": "survey_csv",
        "what": "a column named twice: the last one silently won",
        "code": "result=[r.score for r in sv.parse_survey_csv('participant"
        ",method,instrument,item,score,score\\nP1,VLA,satisfaction,Q1,9,5\\n').responses]",
        "test": "tests/fuzz/test_fuzz_survey_csv.py::test_findings_are_clear_errors",
    },
    {
        "id": "csv-nonascii-score",
        "parser": "survey_csv",
        "what": "int() leniency: '\\u0665' (Arabic-Indic five) and '0_5' were read as 5",
        "code": "result=[r.score for r in "
        "sv.parse_survey_csv(H+'P1,VLA,satisfaction,Q1,0_5\\n').responses]",
        "test": "tests/fuzz/test_fuzz_survey_csv.py::test_findings_are_clear_errors",
    },
    {
        "id": "csv-unicode-line-breaks",
        "parser": "survey_csv",
        "what": "str.splitlines split records at \\v, \\f, \\x1c-\\x1e, \\x85, \\u2028: "
        "a line an editor shows as one was read as two answers, and later line numbers shifted",
        "code": "result=len(sv.parse_survey_csv(H+'"
        "P1,VLA,satisfaction,Q1,5\\u2028P2,VLA,satisfaction,Q1,5\\n').responses)",
        "test": "tests/experiments/test_experiments_surveys.py::test_reader_fixes_found_by_fuzzing",
    },
    {
        "id": "csv-bom",
        "parser": "survey_csv",
        "what": "a UTF-8 byte-order mark (Excel's 'CSV "
        "UTF-8') was refused as 'missing column participant'",
        "code": "p=tmp/'s.csv'; p.write_bytes"
        "(('\\ufeff'+H+'P1,VLA,satisfaction,Q1,5\\n').encode()); result=len(sv.load_survey(p)"
        ".responses)",
        "test": "tests/fuzz/test_fuzz_survey_csv.py::test_findings_bom_and_undecodable_file",
    },
    {
        "id": "csv-undecodable",
        "parser": "survey_csv",
        "what": "bytes that are not UTF-8 escaped as UnicodeDecodeError",
        "code": "p=tmp/'s.csv'; p.write_bytes(H.encode()+b'P1,VLA,"
        "satisfaction,Q1,5\\xff\\n'); result=sv.load_survey(p)",
        "test": "tests/fuzz/test_fuzz_survey_csv.py::test_findings_bom_and_undecodable_file",
    },
    {
        "id": "csv-hash-participant",
        "parser": "survey_csv",
        "what": "write_survey_csv wrote a "
        "participant '#7' unquoted; reading it back dropped the answer as a comment",
        "code": "d=sv.SurveyData((sv.Response('#7','VLA','nasa_tlx','effort',3),)); "
        "result=len(sv.load_survey(sv.write_survey_csv(d, tmp/'h.csv')).responses)",
        "test": "tests/experiments/test_experiments_surveys.py::test_reader_fixes_found_by_fuzzing",
    },
    {
        "id": "ckpt-pickle-message",
        "parser": "checkpoint",
        "what": "a checkpoint holding a "
        "pickled os.system call was refused (weights_only=True) but reported as 'corrupt or "
        "truncated'; torch's own message suggests weights_only=False",
        "code": "import os; "
        "torch.save({'format': 'assistron.policies.embedded', 'x': Evil()}, tmp/'e.pt'); "
        "result=P.EmbeddedPolicy.load(tmp/'e.pt')",
        "test": "tests/policies/"
        "test_policy_checkpoint.py::test_malicious_checkpoint_never_runs_code",
    },
    {
        "id": "ckpt-bit-flip",
        "parser": "checkpoint",
        "what": "one flipped bit in a tensor's bytes "
        "loaded silently as a different weight (torch.load does not check the zip CRC32)",
        "code": "p=tiny(); flip(p); pol=P.EmbeddedPolicy.load(p); result='loaded'",
        "test": "tests/policies/test_policy_checkpoint.py::test_bit_flip_in_weights_is_caught",
    },
    {
        "id": "ckpt-nan-weight",
        "parser": "checkpoint",
        "what": "NaN weights loaded (the policy then returned NaN chunks)",
        "code": "c=ckpt(); c['model']['action_out.bias'][0]="
        "float('nan'); torch.save(c, tmp/'n.pt'); P.EmbeddedPolicy.load(tmp/'n.pt'); "
        "result='loaded'",
        "test": "tests/policies/test_policy_checkpoint.py::"
        "test_inconsistent_contents_are_clear_errors",
    },
    {
        "id": "ckpt-swapped-stats",
        "parser": "checkpoint",
        "what": "quantile stats with q99 < q01 loaded (normalization scale clamped to 2000)",
        "code": "c=ckpt(); s=c['processor']"
        "['action_stats']; s['q01'], s['q99'] = s['q99'], s['q01']; torch.save(c, tmp/'s.pt'); "
        "P.EmbeddedPolicy.load(tmp/'s.pt'); result='loaded'",
        "test": "tests/policies/"
        "test_policy_checkpoint.py::test_inconsistent_contents_are_clear_errors",
    },
    {
        "id": "ckpt-layout-type",
        "parser": "checkpoint",
        "what": "'action_layout' not a dict escaped as AttributeError",
        "code": "c=ckpt(); c['action_layout']=[15, 32, 8]; "
        "torch.save(c, tmp/'l.pt'); result=P.EmbeddedPolicy.load(tmp/'l.pt')",
        "test": "tests/policies/test_policy_checkpoint.py::"
        "test_inconsistent_contents_are_clear_errors",
    },
    {
        "id": "ckpt-layout-mismatch",
        "parser": "checkpoint",
        "what": "config.layout differing "
        "from action_layout passed the expected-layout check (which read action_layout) and "
        "built the model with the other one",
        "code": "c=ckpt(); c['config']['layout']['fps']=10.0;"
        " torch.save(c, tmp/'f.pt'); result=P.EmbeddedPolicy.load(tmp/'f.pt').layout.fps",
        "test": "tests/policies/test_policy_checkpoint.py::"
        "test_inconsistent_contents_are_clear_errors",
    },
    {
        "id": "ckpt-huge-config",
        "parser": "checkpoint",
        "what": "a config with depth 10**6 "
        "started building a million layers (time/memory until killed)",
        "code": "c=ckpt(); "
        "c['config']['depth']=10**6; torch.save(c, tmp/'d.pt'); "
        "result=P.EmbeddedPolicy.load(tmp/'d.pt')",
        "test": "tests/policies/"
        "test_policy_checkpoint.py::test_oversized_config_is_refused_before_building",
    },
    {
        "id": "ckpt-nan-period",
        "parser": "checkpoint",
        "what": "config.min_period = NaN loaded (NaN time embedding)",
        "code": "c=ckpt(); c['config']['min_period']=float('nan'); "
        "torch.save(c, tmp/'t.pt'); P.EmbeddedPolicy.load(tmp/'t.pt'); result='loaded'",
        "test": "tests/fuzz/test_fuzz_checkpoint.py::test_policy_findings",
    },
    {
        "id": "ckpt-text-encoder",
        "parser": "checkpoint",
        "what": "a checkpoint trained with another instruction encoder loaded with MiniLM silently",
        "code": "c=ckpt(); "
        "c['text_encoder']='bert-base-uncased'; torch.save(c, tmp/'b.pt'); "
        "P.EmbeddedPolicy.load(tmp/'b.pt'); result='loaded'",
        "test": "tests/policies/"
        "test_policy_checkpoint.py::test_foreign_text_encoder_needs_an_explicit_encoder",
    },
    {
        "id": "det-truncated",
        "parser": "checkpoint",
        "what": "a truncated detector file escaped as a raw torch RuntimeError/UnpicklingError",
        "code": "p=det(); p.write_bytes("
        "p.read_bytes()[:100000]); result=D.InteractionDetector.load(p)",
        "test": "tests/detector/"
        "test_detector_model.py::test_corrupt_or_inconsistent_detector_files",
    },
    {
        "id": "det-config",
        "parser": "checkpoint",
        "what": "detector config problems escaped as "
        "KeyError/TypeError or loaded (std 0: NaN p_it; image_size 10**6: a huge resize at the "
        "first frame)",
        "code": "b=torch.load(det(), weights_only=True); b['config']['std']=[0.2, "
        "0.0, 0.2]; torch.save(b, tmp/'s.pt'); D.InteractionDetector.load(tmp/'s.pt'); "
        "result='loaded'",
        "test": "tests/detector/test_detector_model.py::"
        "test_corrupt_or_inconsistent_detector_files",
    },
    {
        "id": "det-fc-bias",
        "parser": "checkpoint",
        "what": "a detector state without fc.bias "
        "passed the ResNet-18 check and escaped from load_state_dict as RuntimeError (found by "
        "test_load_net_state_mutations)",
        "code": "b=torch.load(det(), weights_only=True); "
        "b['nets']['unified'].pop('fc.bias'); torch.save(b, tmp/'f.pt'); "
        "result=D.InteractionDetector.load(tmp/'f.pt')",
        "test": "tests/detector/"
        "test_detector_model.py::test_corrupt_or_inconsistent_detector_files",
    },
    {
        "id": "det-nan",
        "parser": "checkpoint",
        "what": "NaN detector weights loaded",
        "code": "b=torch.load(det(), weights_only=True); b['nets']['unified']['fc.bias'][0]="
        "float('nan'); torch.save(b, tmp/'n.pt'); D.InteractionDetector.load(tmp/'n.pt'); "
        "result='loaded'",
        "test": "tests/detector/test_detector_model.py::"
        "test_corrupt_or_inconsistent_detector_files",
    },
]

FOUND_BY = {
    "det-fc-bias": "hypothesis: tests/fuzz/test_fuzz_checkpoint.py::test_load_net_state_mutations"
    " (CI profile, 200 examples), in the first run",
    "map-inexact-int": "hypothesis: test_any_document_is_rejected_or_loaded_exactly in the first "
    "benchmarks/fuzz.py run (4000 examples; 274 tried when it failed)",
}

NOTES = [
    "The first version of the checkpoint checks built the config's network on "
    "torch.device('meta') to compare shapes; its first use imported torch._dynamo and triton "
    "(1.4 s, 150 MB) at every policy load, and would have crashed a process that loads a policy "
    "after its first EGL context (assistron.util.gl). Found by the without-fix soak "
    "(benchmarks/soak_episodes.py), which stopped crashing; replaced by an exact parameter count "
    "(tests/policies/test_policy_checkpoint.py::test_loading_does_not_import_triton).",
    "A detector config whose num_classes or variant was a tensor made the new validation code "
    "raise 'Boolean value of Tensor ... is ambiguous' (found by "
    "test_detector_structural_mutations); the checks now test types first.",
    "glibc malloc checks: not applicable in-process here, see benchmarks/results/"
    "soak_episodes.json (runs.malloc_check.heap_probe).",
]

REPLAY = r"""
import json, signal, sys, tempfile, traceback
from pathlib import Path
sys.path.insert(0, SRC)
import torch
torch.set_num_threads(1)
from assistron.teleop import mapping as M
from assistron.experiments import surveys as sv
from assistron.policies.embedded import policy as P
from assistron.policies.embedded import EmbeddedProcessor, tiny_config
from assistron.policies.embedded.processor import QuantileStats
from assistron.detector import model as D
H = "participant,method,instrument,item,score\n"

class Evil:
    def __reduce__(self):
        import os
        return os.system, ("true",)

def tiny():
    torch.manual_seed(0)
    cfg = tiny_config()
    e = cfg.layout.executed_dims
    st = QuantileStats(-torch.linspace(0.5, 2.0, e), torch.linspace(0.3, 1.5, e), torch.zeros(e),
                       torch.ones(e))
    pol = P.EmbeddedPolicy(cfg, EmbeddedProcessor(cfg, st, QuantileStats.identity(8), (48, 48)))
    return pol.save(Path(tempfile.mkdtemp()) / "p.pt")

def ckpt():
    return torch.load(tiny(), weights_only=True)

def flip(p):
    import zipfile
    raw = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as z:
        info = max(z.infolist(), key=lambda i: i.file_size)
    h = info.header_offset
    start = h + 30 + int.from_bytes(raw[h + 26:h + 28], "little")
    start += int.from_bytes(raw[h + 28:h + 30], "little")
    raw[start + info.file_size // 2] ^= 0x10
    p.write_bytes(bytes(raw))

def det():
    d = D.InteractionDetector(D.DetectorConfig(image_size=32, variant="unified"))
    return d.save(Path(tempfile.mkdtemp()) / "d.pt")

def alarm(*_):
    raise TimeoutError("still running after 10 s")
signal.signal(signal.SIGALRM, alarm)
out = {}
for f in json.loads(sys.stdin.read()):
    tmp = Path(tempfile.mkdtemp())
    env = dict(globals(), tmp=tmp)
    signal.alarm(10)
    try:
        exec(f["code"], env)
        res = {"outcome": "returned", "value": repr(env.get("result"))[:200]}
    except BaseException as exc:
        res = {"outcome": "raised", "type": type(exc).__name__,
               "user_error": any(c.__name__ == "UserError" for c in type(exc).__mro__),
               "message": str(exc)[:300]}
    signal.alarm(0)
    out[f["id"]] = res
import assistron
out["_source"] = {"outcome": "info", "value": assistron.__file__}
print("REPLAY " + json.dumps(out))
"""


def replay(src: Path) -> dict[str, Any]:
    code = REPLAY.replace("sys.path.insert(0, SRC)", f"sys.path.insert(0, {str(src)!r})")
    proc = subprocess.run(
        [sys.executable, "-c", code],
        input=json.dumps(FINDINGS),
        cwd=tempfile.gettempdir(),
        capture_output=True,
        text=True,
        check=False,
        timeout=1800,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(src)},
    )
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("REPLAY ")), None)
    if line is None:
        return {"error": proc.stderr[-2000:]}
    return json.loads(line.removeprefix("REPLAY "))


def findings_phase(baseline_rev: str) -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as old:
        archive = subprocess.run(
            ["git", "archive", baseline_rev, "src"], cwd=ROOT, capture_output=True, check=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", old], input=archive, check=True)
        before = replay(Path(old) / "src")
    after = replay(ROOT / "src")
    rows = []
    for f in FINDINGS:
        found = FOUND_BY.get(f["id"], "targeted probe while writing the properties")
        rows.append(
            {k: f[k] for k in ("id", "parser", "what", "test")}
            | {
                "found_by": found,
                "before": before.get(f["id"], before.get("error")),
                "after": after.get(f["id"], after.get("error")),
            }
        )
    return rows


# ---------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples-map", type=int, default=4000)
    p.add_argument("--examples-csv", type=int, default=3000)
    p.add_argument("--examples-ckpt", type=int, default=1200)
    p.add_argument("--atheris-seconds", type=int, default=75)
    p.add_argument("--baseline-rev", default="7925540", help="the sources before the fixes")
    p.add_argument("--out", default=str(RESULTS))
    p.add_argument("--atheris-child", choices=("toml", "csv", "checkpoint"), help=argparse.SUPPRESS)
    p.add_argument("--seconds", type=int, default=60, help=argparse.SUPPRESS)
    p.add_argument("--report", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.atheris_child:
        atheris_child(args.atheris_child, args.seconds, Path(args.report))
        return 0

    t0 = time.perf_counter()
    out: dict[str, Any] = {
        "what": "fuzzing of every parser of outside input (see benchmarks/fuzz.py)",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": f"{os.cpu_count()} CPU cores, shared with other jobs; torch 1 thread",
    }
    path = Path(args.out)

    def save() -> None:
        out["wall_s"] = round(time.perf_counter() - t0, 1)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(out, indent=1, ensure_ascii=False) + "\n")

    counts = {
        "gamepad_map": args.examples_map,
        "survey_csv": args.examples_csv,
        "checkpoint": args.examples_ckpt,
    }
    out["hypothesis"] = {}
    for parser, n in counts.items():
        print(f"hypothesis {parser}: ASSISTRON_FUZZ_EXAMPLES={n}", file=sys.stderr, flush=True)
        out["hypothesis"][parser] = hypothesis_run(parser, n)
        save()
    out["atheris"] = {}
    for target in ("toml", "csv", "checkpoint"):
        print(f"atheris {target}: {args.atheris_seconds} s", file=sys.stderr, flush=True)
        out["atheris"][target] = atheris_run(target, args.atheris_seconds)
        save()
    parser_of = {"toml": "gamepad_map", "csv": "survey_csv", "checkpoint": "checkpoint"}
    out["inputs_tried_per_parser"] = {
        parser: {
            "hypothesis": out["hypothesis"][parser]["inputs_tried"],
            "atheris": next(
                (v["inputs_tried"] for k, v in out["atheris"].items() if parser_of[k] == parser), 0
            ),
        }
        for parser in counts
    }
    out["open_findings"] = {
        "hypothesis": {
            f"{parser}::{name}": t["failure"]
            for parser, r in out["hypothesis"].items()
            for name, t in r["tests"].items()
            if t["outcome"] != "passed"
        },
        "atheris": {t: r["findings"] for t, r in out["atheris"].items() if r["findings"]},
    }
    print(f"findings replay before ({args.baseline_rev}) / after", file=sys.stderr, flush=True)
    out["fixed_findings"] = findings_phase(args.baseline_rev)
    out["notes"] = NOTES
    save()
    print(json.dumps(out["inputs_tried_per_parser"]), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
