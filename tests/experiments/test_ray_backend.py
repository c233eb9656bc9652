"""assistron.experiments.ray_backend on a real local Ray (2 CPUs): the same results as the local
backend, resume, failures, models shipped through the object store. No mocks."""

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import ray

from assistron.assembly.system import DEFAULT_POLICY, Models
from assistron.errors import ConfigError
from assistron.experiments import ray_backend
from assistron.experiments.harness import specs_for
from assistron.experiments.sweep import run_sweep
from assistron.users.profiles import profile

USERS = [profile("expert"), profile("novice")]
SUBTASKS = ("open_drawer",)
CUT_S = 25.0


def _specs():
    direct = specs_for(["direct"], USERS, seed=0, subtasks=SUBTASKS, time_limit_s=CUT_S)
    vla = specs_for(["vla"], USERS[:1], seed=0, subtasks=SUBTASKS, time_limit_s=CUT_S)
    return direct + vla  # 2 Direct users + one VLA episode (ships the policy checkpoint)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _episodes(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "episodes").glob("*.json"))}


@pytest.fixture(scope="module")
def session():
    """A local Ray with 2 CPUs, its session files and the workers' model cache in a short
    temporary folder (removed at the end); no dashboard, no worker logs on the driver."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    root = Path(tempfile.mkdtemp(prefix="ray-t-"))  # AF_UNIX socket paths must stay short
    cache = root / "models"
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=150 * 2**20,
        _temp_dir=str(root / "session"),
        runtime_env={"env_vars": {ray_backend.CACHE_ENV: str(cache)}},
        logging_level="WARNING",
    )
    try:
        yield {"cache": cache}
    finally:
        ray.shutdown()
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def sweeps(session, tmp_path_factory):
    """The same sweep on both backends. The Ray run gets the policy only from the object store:
    the driver's copy of the checkpoint is deleted after :func:`ray_backend.ship` read it."""
    tmp = tmp_path_factory.mktemp("ray_sweeps")
    copy = tmp / "ckpt" / "policy.pt"
    copy.parent.mkdir()
    shutil.copyfile(DEFAULT_POLICY, copy)
    models = Models.resolve(policy=copy)
    specs = _specs()
    local = run_sweep(specs, models, tmp / "local", progress=False, in_process=True)
    shipped = ray_backend.ship(models, specs)
    shutil.rmtree(copy.parent)
    remote = run_sweep(
        specs, shipped, tmp / "ray", workers=2, progress=False, backend="ray", record=tmp / "rec"
    )
    return {
        "tmp": tmp,
        "specs": specs,
        "local": local,
        "ray": remote,
        "shipped": shipped,
        "driver_policy": copy,
        "cache": session["cache"],
    }


def test_ray_results_equal_the_local_backends(sweeps):
    local, remote = _episodes(sweeps["tmp"] / "local"), _episodes(sweeps["tmp"] / "ray")
    assert sorted(local) == sorted(s.key for s in sweeps["specs"]) == sorted(remote)
    for key in local:
        assert remote[key] == local[key], key  # every field, floats exactly; no timing fields
    assert sorted(r["key"] for r in sweeps["ray"]) == sorted(local)
    vla = local["vla__expert__seed0"]
    assert vla["timeline"]["t"] and vla["mode_share"] != {"direct": 1.0}
    assert all(r["success"]["open_drawer"] for r in local.values() if r["method"] == "direct")
    assert not (sweeps["tmp"] / "ray" / "failures.json").exists()


def test_the_policy_reaches_the_workers_through_the_object_store(sweeps):
    shipped = sweeps["shipped"]
    assert not sweeps["driver_policy"].exists()  # deleted before any worker started
    assert shipped.detector is None  # Direct and VLA never load the detector: not shipped
    assert shipped.policy.sha256 == _sha256(DEFAULT_POLICY)
    worker_path = Path(ray.get(ray.remote(ray_backend.materialize).remote(shipped.policy)))
    assert worker_path != sweeps["driver_policy"]
    assert worker_path == sweeps["cache"] / shipped.policy.sha256 / "policy.pt"
    assert _sha256(worker_path) == shipped.policy.sha256


def test_a_local_folder_is_shipped_whole_and_a_damaged_cache_file_is_replaced(sweeps, tmp_path):
    folder = tmp_path / "pretrained_model"  # the layout of a local lerobot:FOLDER checkpoint
    (folder / "sub").mkdir(parents=True)
    (folder / "config.json").write_text('{"type": "tiny"}')
    (folder / "sub" / "model.safetensors").write_bytes(os.urandom(4096))
    vla = [s for s in sweeps["specs"] if s.method == "vla"]
    shipped = ray_backend.ship(Models(policy=f"lerobot:{folder}"), vla)
    assert shipped.policy.folder and shipped.policy_backend == "lerobot"
    there = Path(ray.get(ray.remote(ray_backend.materialize).remote(shipped.policy)))
    assert there != folder and there.name == folder.name
    for rel in ("config.json", "sub/model.safetensors"):
        assert (there / rel).read_bytes() == (folder / rel).read_bytes()
    assert ray_backend.ship(Models(policy="lerobot:lerobot/pi05_base"), vla).policy is None  # hub

    blob = sweeps["shipped"].policy
    damaged = tmp_path / "cache" / blob.sha256 / blob.name
    damaged.parent.mkdir(parents=True)
    damaged.write_bytes(b"half a download")
    assert ray_backend.materialize(blob, tmp_path / "cache") == damaged
    assert _sha256(damaged) == blob.sha256


def test_a_rerun_runs_only_the_missing_episodes(sweeps):
    out = sweeps["tmp"] / "ray"
    files = sorted((out / "episodes").glob("*.json"))
    stamps = {f.name: f.stat().st_mtime_ns for f in files}
    again = run_sweep(sweeps["specs"], sweeps["shipped"], out, progress=False, backend="ray")
    assert {f.name: f.stat().st_mtime_ns for f in files} == stamps  # nothing re-run
    assert len(again) == len(files)

    gone = out / "episodes" / "direct__novice__seed1.json"
    before = json.loads(gone.read_text())
    gone.unlink()
    run_sweep(sweeps["specs"], sweeps["shipped"], out, workers=2, progress=False, backend="ray")
    assert json.loads(gone.read_text()) == before  # re-run, same result
    assert {f.name: f.stat().st_mtime_ns for f in files if f != gone} == {
        k: v for k, v in stamps.items() if k != gone.name
    }  # only that one


def test_ray_results_land_in_the_record_as_they_finish(sweeps):
    from assistron.experiments import records

    rec = sweeps["tmp"] / "rec"
    assert records.recorded(rec) == {r["key"] for r in sweeps["ray"]}
    for r in sweeps["ray"]:
        assert records.read(records.record_path(rec, r["key"])) == r


def test_an_episode_that_raises_is_recorded_and_the_rest_finish(sweeps, tmp_path):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a torch checkpoint")
    specs = [s for s in sweeps["specs"] if s.user.name == "expert"]  # Direct and VLA, expert
    out = tmp_path / "out"
    results = run_sweep(specs, Models.resolve(policy=bad), out, progress=False, backend="ray")
    assert [r["key"] for r in results] == ["direct__expert__seed0"]
    failures = json.loads((out / "failures.json").read_text())
    assert list(failures) == ["vla__expert__seed0"]
    reason = failures["vla__expert__seed0"]
    assert reason.startswith("the episode raised") and "broken.pt" in reason, reason
    # fixed models: the rerun runs only the failed episode and clears failures.json
    results = run_sweep(specs, sweeps["shipped"], out, progress=False, backend="ray")
    assert sorted(r["key"] for r in results) == sorted(s.key for s in specs)
    assert not (out / "failures.json").exists()


def test_an_unreachable_address_names_the_fix(tmp_path):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    specs = _specs()[:1]
    with pytest.raises(ConfigError, match=r"ray start --head.*--address"):
        run_sweep(
            specs, Models(), tmp_path, progress=False, backend="ray", address=f"127.0.0.1:{port}"
        )
    with pytest.raises(ConfigError, match="--backend ray"):
        run_sweep(specs, Models(), tmp_path, progress=False, address="auto")
    with pytest.raises(ConfigError, match="unknown sweep backend"):
        run_sweep(specs, Models(), tmp_path, progress=False, backend="dask")


def test_a_sweep_that_captures_files_is_refused_on_ray(tmp_path):
    from assistron.experiments.start_states import StateCapture

    with pytest.raises(ConfigError, match="runs locally, not on Ray"):
        run_sweep(
            _specs()[:1], Models(), tmp_path, progress=False, backend="ray", capture=StateCapture()
        )
    assert not (tmp_path / "episodes").exists()  # refused before any episode ran


def test_the_cli_flags_reach_the_sweep():
    from assistron.app import cli

    parser = cli.build_parser()
    args = parser.parse_args(["experiment", "blending", "--backend", "ray", "--address", "auto"])
    assert (args.backend, args.address) == ("ray", "auto")
    args = parser.parse_args(["experiment", "scene-recovery"])
    assert (args.backend, args.address) == ("local", None)


def test_ray_is_imported_only_for_the_ray_backend():
    code = (
        "import sys, assistron, assistron.app.cli, assistron.experiments.cli, "
        "assistron.experiments.harness; assert 'ray' not in sys.modules, 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
