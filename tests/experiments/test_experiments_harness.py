"""assistron.experiments.harness / scene_recovery / ablation: sweeps, resume, reports."""

import json

import numpy as np
import pytest

from assistron.assembly.system import Models
from assistron.experiments import ablation, scene_recovery
from assistron.experiments.harness import EpisodeSpec, specs_for
from assistron.experiments.sweep import run_sweep
from assistron.users.profiles import profile


def test_specs_pair_every_user_with_the_same_scene_under_every_method():
    users = [profile("expert"), profile("novice")]
    specs = specs_for(["direct", "vla"], users, seed=10, repeats=2)
    assert len(specs) == 8
    for user in users:
        seeds = {(s.method, s.seed) for s in specs if s.user == user}
        assert {seed for m, seed in seeds if m == "direct"} == {
            seed for m, seed in seeds if m == "vla"
        }
    blend = specs_for(["assist_only"], users[:1], blendings=("linear", "posterior"))
    assert [s.blending for s in blend] == ["linear", "posterior"]


def test_sweep_writes_each_episode_and_resumes(tmp_path):
    users = [profile("expert"), profile("novice")]
    specs = specs_for(["direct"], users, seed=0, subtasks=("open_drawer",), time_limit_s=40)
    results = run_sweep(specs, Models(), tmp_path, workers=1, progress=False, in_process=True)
    assert len(results) == 2 and all(r["success"]["open_drawer"] for r in results)
    files = sorted((tmp_path / "episodes").glob("*.json"))
    stamps = [f.stat().st_mtime_ns for f in files]
    again = run_sweep(specs, Models(), tmp_path, workers=1, progress=False, in_process=True)
    assert [f.stat().st_mtime_ns for f in files] == stamps  # nothing re-run
    assert sorted(r["key"] for r in again) == sorted(r["key"] for r in results)

    rep = scene_recovery.report(results, tmp_path)
    summary = json.loads((tmp_path / "scene_recovery.json").read_text())["summary"]
    direct = summary["methods"]["direct"]
    assert direct["n"] == 2 and direct["partial_success_mean"] == 1.0
    assert (tmp_path / "objective_results.png").stat().st_size > 10_000
    assert "| Direct joystick | 2 | 100.0% (96.3%)" in rep["markdown"]


def _rows(pairs):
    rows = []
    for i, (d, a) in enumerate(pairs):
        for method, t in (("direct", d), ("assistron", a)):
            rows.append(
                {
                    "method": method,
                    "user": f"u{i}",
                    "seed": i,
                    "completion_time": t,
                    "partial_success": 1.0,
                    "joystick_share": 0.5,
                    "voice_share": 0.1,
                    "timed_out": False,
                    "success": {"open_drawer": True},
                }
            )
    return rows


def test_paper_statistics_on_synthetic_results():
    base = [(300, 250), (200, 190), (400, 300), (350, 290), (250, 240)]
    rows = _rows(base + [(d + 10, a + 5) for d, a in base])
    s = scene_recovery.summarize(rows)
    pr = s["tests"]["pearson_direct_time_vs_improvement"]
    assert pr["n"] == 10 and pr["r"] > 0.9  # slower Direct users gain more, by construction
    assert "markdown" in s["tests"]["completion_time"]
    # every Assistron run at the cut: improvement = Direct - 420 would give r = 1 -- not reported
    for r in rows:
        if r["method"] == "assistron":
            r["completion_time"] = 420.0
    s = scene_recovery.summarize(rows)
    pr = s["tests"]["pearson_direct_time_vs_improvement"]
    assert pr["r"] is None and "not computed" in pr["note"]
    assert "not computed" in scene_recovery.markdown(s)


def test_no_correlation_is_reported_for_a_handful_of_users():
    s = scene_recovery.summarize(_rows([(300, 250), (200, 190), (400, 300)]))  # like make demo
    pr = s["tests"]["pearson_direct_time_vs_improvement"]
    assert pr["r"] is None and pr["n"] == 3 and "< 10" in pr["note"]
    assert "not computed: 3 paired users" in scene_recovery.markdown(s)


def test_blending_summary_and_smoothness_need_chunks():
    rows = [
        {
            "blending": b,
            "completion_time": t,
            "trajectory_length": L,
            "partial_success": 1.0,
            "chunks": [],
            "key": f"{b}{t}",
        }
        for b, ts in (("direct", (50, 60, 55)), ("posterior", (40, 42, 45)))
        for t, L in zip(ts, (1.0, 1.2, 1.1), strict=True)
    ]
    s = ablation.summarize(rows)
    assert s["blendings"]["posterior"]["completion_time_median"] == 42
    assert "markdown" in s["tests"]["completion_time"]
    assert "error" in ablation.smoothness(rows)


def test_methods_that_need_models_say_how_to_get_them(tmp_path):
    spec = EpisodeSpec("assistron", profile("expert"), 0, ("open_drawer",))
    missing = Models(policy=str(tmp_path / "missing.pt"))
    with pytest.raises(FileNotFoundError, match="assistron policy train"):
        run_sweep([spec], missing, tmp_path, progress=False, in_process=True)
    with pytest.raises(FileNotFoundError, match="not found"):
        Models.resolve(policy=tmp_path / "missing.pt")
    with pytest.raises(FileNotFoundError, match=r"dagger\.py round"):
        Models.resolve(policy=f"state:{tmp_path / 'missing.pt'}")
    with pytest.raises(ValueError, match="duplicate"):
        run_sweep([spec, spec], Models(), tmp_path, progress=False, in_process=True)


def test_run_users_takes_the_first_users_of_the_full_population():
    from assistron.app import cli
    from assistron.experiments.cli import _users
    from assistron.users.profiles import population

    parser = cli.build_parser()
    args = parser.parse_args(["experiment", "scene-recovery", "--users", "17", "--run-users", "5"])
    assert _users(args) == population(17, seed=0)[:5]  # not population(5)
    args = parser.parse_args(["experiment", "scene-recovery", "--users", "4", "--run-users", "9"])
    with pytest.raises(ValueError, match=r"--run-users must lie in 1\.\.4"):
        _users(args)


def test_sigma_u_of_a_spec_reaches_the_loop():
    from assistron.control.loop import LoopConfig

    (spec,) = specs_for(
        ["direct"], [profile("expert")], subtasks=("open_drawer",), sigma_u_var=0.001
    )
    assert spec.system_config(Models()).loop.sigma_u_var == 0.001
    (default,) = specs_for(["direct"], [profile("expert")], subtasks=("open_drawer",))
    assert default.system_config(Models()).loop.sigma_u_var == LoopConfig().sigma_u_var


def test_a_perturbed_episode_starts_nudged_and_is_kept_apart():
    from assistron.experiments.harness import build_episode, perturb_start

    (plain,) = specs_for(["direct"], [profile("expert")], 3, ("open_drawer",))
    (nudged,) = specs_for(["direct"], [profile("expert")], 3, ("open_drawer",), perturb_rad=1e-9)
    assert nudged.key == plain.key + "__perturb1e-09"
    system = build_episode(nudged, Models())
    try:
        loop, env = system.loop, system.env
        loop.reset(seed=3)
        q0 = np.array(loop.obs["joint_position"], np.float64)
        before = env.data.qpos[:].copy()
        perturb_start(loop, env, 1e-6, 3)  # float32 observations resolve 1e-6, not 1e-9
        moved = env.data.qpos[:] - before
        assert np.count_nonzero(moved) == 7 and np.allclose(np.abs(moved[moved != 0]), 1e-6)
        assert not np.array_equal(np.array(loop.obs["joint_position"], np.float64), q0)
    finally:
        system.close()


def test_common_users_keeps_only_users_that_ran_every_method():
    from assistron.experiments.harness import common_users

    counts = (("direct", 5), ("vla", 2), ("assistron", 3))
    rows = [
        {"method": m, "user": f"user{i:02d}", "seed": 100 + i} for m, n in counts for i in range(n)
    ]
    kept = common_users(rows, "method")
    assert {(r["method"], r["user"]) for r in kept} == {
        (m, u) for m in ("direct", "vla", "assistron") for u in ("user00", "user01")
    }
    assert common_users([], "method") == []


def test_a_simulated_delay_gives_the_same_episode_on_any_machine_sync_and_async():
    """The inference delay is simulated in simulated time, seeded by the scene: two runs give
    the same episode (whatever the machine's load); synchronous execution with the delay stalls
    the loop (robot-side periods), asynchronous execution waits only for the first chunk and
    splices the next ones in (smaller inter-chunk jumps)."""
    from assistron.experiments.harness import run_episode

    def episode(execution):
        spec = EpisodeSpec(
            "vla",
            profile("novice"),
            3,
            ("open_drawer",),
            time_limit_s=6.0,
            simulated_delay="0.2",
            execution=execution,
        )
        return run_episode(spec, Models())

    sync, again = episode("sync"), episode("sync")
    assert sync.to_dict() == again.to_dict()
    # 0.2 s = 3 periods: the robot side coasted 3 periods for every chunk planned
    assert sync.execution["stalled_periods"] == 3 * sync.execution["chunks"] > 0
    asy = episode("async")
    assert asy.to_dict() == episode("async").to_dict()
    assert asy.execution["stalled_periods"] == 0 and asy.execution["chunks"] > 0
    assert asy.execution["starved_ticks"] >= 3  # only the first chunk is waited for
    # the arm sees stop-and-go at every synchronous chunk boundary, a splice with RTC
    assert np.median(asy.execution["jumps"]) < 0.5 * np.median(sync.execution["jumps"])


@pytest.mark.parametrize("command", ["scene-recovery", "blending"])
def test_the_variant_flags_reach_every_spec(monkeypatch, tmp_path, command):
    from assistron.app import cli
    from assistron.experiments import sweep

    seen = []
    monkeypatch.setattr(sweep, "run_sweep", lambda specs, *a, **k: seen.extend(specs) or [])
    monkeypatch.setattr(scene_recovery, "report", lambda *a, **k: {"markdown": ""})
    monkeypatch.setattr(ablation, "report", lambda *a, **k: {"markdown": ""})
    flags = [
        "--sigma-u",
        "0.01",
        "--assist-hold",
        "0.5",
        "--handover-cooldown",
        "1.5",
        "--delay",
        "0.1",
        "--execution",
        "async",
        "--assist-hold-rule",
        "agree",
        "--perturb",
        "1e-9",
        "--jacobian",
        "vjp",
        "--prior-std",
        "0.06",
        "--max-weight",
        "8",
        "--intent-handover",
        "2",
    ]
    assert cli.main(["experiment", command, "--users", "2", "--out", str(tmp_path), *flags]) == 0
    assert seen and {
        (
            s.sigma_u_var,
            s.assist_hold_s,
            s.handover_cooldown_s,
            s.simulated_delay,
            s.execution,
            s.assist_hold_rule,
            s.perturb_rad,
        )
        for s in seen
    } == {(0.01, 0.5, 1.5, "0.1", "async", "agree", 1e-9)}
    arbitration = {s.system_config(Models()).loop.arbitration for s in seen}
    assert {a.intent_handover_steps for a in arbitration} == {30}
    fusion = {"jacobian": "vjp", "prior_std": 0.06, "max_weight": 8.0}
    assert all(
        s.blend_params == (fusion if s.blending == "posterior" else {})
        and s.system_config(Models()).loop.blend_params == s.blend_params
        for s in seen
    )


def test_a_bad_fusion_parameter_is_refused_before_any_episode(tmp_path):
    from assistron.app import cli

    code = cli.main(
        [
            "experiment",
            "scene-recovery",
            "--users",
            "1",
            "--out",
            str(tmp_path),
            "--max-weight",
            "-1",
        ]
    )
    assert code == 2


def test_each_result_records_the_protocol_it_ran(tmp_path):
    (spec,) = specs_for(
        ["direct"],
        [profile("expert")],
        0,
        ("open_drawer",),
        time_limit_s=2.0,
        sigma_u_var=0.001,
        blend_params={"jacobian": "vjp"},
    )
    (res,) = run_sweep([spec], Models(), tmp_path, in_process=True, progress=False)
    proto = res["protocol"]
    assert proto["sigma_u_var"] == 0.001 and proto["blend_params"] == {"jacobian": "vjp"}
    assert proto["method"] == "direct" and proto["time_limit_s"] == 2.0
    assert proto["policy"] == "the shipped default" and proto["user"] == "expert"
