"""assistron.viz.rerun_log: a real loop run written to an .rrd and read back with Rerun's own
reader (``rerun.chunk.RrdReader``), the replay of a recorded ``assistron run`` episode, and the
``assistron episode view`` command."""

from __future__ import annotations

import io
import json
import socket
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import torch
from PIL import Image

from assistron.control.loop import LoopConfig, SharedAutonomyLoop
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.sim.robot import SimRobot
from assistron.teleop.devices import ScriptedTeleop
from assistron.teleop.ik import IKConfig, TwistIK
from assistron.teleop.mapping import axes_from_controls as pad
from assistron.teleop.person import PersonInput
from assistron.viz import RerunLogger, TcpKinematics, replay_episode
from loop_helpers import ConstantDetector, GaussianChunkPolicy

torch.set_num_threads(1)
TICKS = 30


def read_rrd(path: Path) -> tuple[dict[str, list[dict]], dict[str, list[dict]], list]:
    """Rows per entity (non-static, sorted by tick) and static rows, via Rerun's reader."""
    store = rr.chunk.RrdReader(path).stream().collect()
    rows: dict[str, list[dict]] = defaultdict(list)
    static: dict[str, list[dict]] = defaultdict(list)
    timelines = []
    for chunk in store.stream():
        cols = chunk.to_record_batch().to_pydict()
        target = static if chunk.is_static else rows
        entity = chunk.entity_path.lstrip("/")
        if not chunk.is_static:
            timelines.append((entity, tuple(sorted(chunk.timeline_names))))
        for i in range(chunk.num_rows):
            target[entity].append({k: v[i] for k, v in cols.items()})
    for v in rows.values():
        v.sort(key=lambda r: (r["tick"], r["rerun.controls.RowId"]))
    return dict(rows), dict(static), timelines


def _jpeg(row: dict) -> np.ndarray:
    assert row["EncodedImage:media_type"] == ["image/jpeg"]
    return np.asarray(Image.open(io.BytesIO(bytes(row["EncodedImage:blob"][0]))).convert("RGB"))


@pytest.fixture(scope="module")
def env():
    e = SceneRecoveryEnv(EnvConfig())  # both cameras at 224 px
    yield e
    e.close()


def _loop(env) -> SharedAutonomyLoop:
    ik = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="dls")
    frames = [pad()] * 3 + [pad(left=(0.0, 1.0))] * 10 + [pad(pressed=("a",))] * 5
    cfg = LoopConfig(detector_every_step=False)  # p_it only when it can change the mode
    loop = SharedAutonomyLoop(
        SimRobot(env),
        GaussianChunkPolicy(reach=0.2),
        ConstantDetector(),
        PersonInput(ScriptedTeleop(frames)),
        ik,
        config=cfg,
        prompt="open the drawer",
    )
    loop.reset(seed=0)
    return loop


@pytest.fixture(scope="module")
def recorded(env, tmp_path_factory):
    """A real 2-second loop run logged to an .rrd, with what the loop saw and planned."""
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    loop = _loop(env)
    plans, obs_seen = [], []
    with RerunLogger.to_file(path) as log:
        log.attach(loop, env)
        logged_plan = loop.on_plan
        loop.on_plan = lambda ev: (
            plans.append((ev, loop.obs["joint_position"].copy())),
            logged_plan(ev),
        )
        for _ in range(TICKS):
            obs_seen.append({k: np.array(v) for k, v in loop.obs.items()})
            log.step(loop)
    return path, loop.records, obs_seen, plans


def test_every_tick_is_on_both_sim_timelines(recorded) -> None:
    path, records, obs_seen, _ = recorded
    rows, static, timelines = read_rrd(path)
    assert {tl for _, tl in timelines} == {("sim_time", "tick")}  # no wall-clock time line
    every_tick = [
        "camera/exterior",
        "camera/wrist",
        "detector/threshold",
        "mode/code",
        "command/decided",
        "command/executed",
        "world/tcp",
        "world/objects",
    ]
    for entity in every_tick:
        assert [r["tick"] for r in rows[entity]] == list(range(TICKS)), entity
        times = [r["sim_time"].total_seconds() for r in rows[entity]]
        np.testing.assert_allclose(times, [rec.t for rec in records], atol=1e-9)
    assert "world/table" in static and "user/qd" in static  # series names, scene
    assert len(rr.chunk.RrdReader(path).blueprints()) == 1  # the default layout travels along
    # the cameras: JPEG of the observation the loop acted on, 224 x 224 RGB
    for t in (0, TICKS // 2, TICKS - 1):
        for key, entity in (("exterior_image", "camera/exterior"), ("wrist_image", "camera/wrist")):
            img = _jpeg(rows[entity][t])
            assert img.shape == (224, 224, 3)
            assert np.abs(img.astype(float) - obs_seen[t][key]).mean() < 6.0
    # commands exactly as the records say
    for r, rec in zip(rows["command/executed"], records, strict=True):
        np.testing.assert_allclose(r["Scalars:scalars"], rec.executed, rtol=0, atol=0)
    for r, rec in zip(rows["command/decided"], records, strict=True):
        np.testing.assert_allclose(r["Scalars:scalars"], rec.action, rtol=0, atol=0)


def test_p_it_only_when_evaluated_mode_and_prompt_on_change(recorded) -> None:
    path, records, _, _ = recorded
    rows, _, _ = read_rrd(path)
    evaluated = [(i, rec.p_it) for i, rec in enumerate(records) if rec.p_it is not None]
    assert 0 < len(evaluated) < TICKS  # the detector skipped some ticks: nothing logged then
    assert [(r["tick"], r["Scalars:scalars"][0]) for r in rows["detector/p_it"]] == evaluated
    assert all(r["Scalars:scalars"] == [0.5] for r in rows["detector/threshold"])
    modes = [rec.mode.value for rec in records]
    assert {"auto", "assist"} <= set(modes)
    changes = [(i, m.upper()) for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert [(r["tick"], r["StateChange:state"][0]) for r in rows["mode/state"]] == changes
    codes = {"auto": 0.0, "assist": 1.0}
    assert [r["Scalars:scalars"][0] for r in rows["mode/code"]] == [codes[m] for m in modes]
    assert [r["TextDocument:text"] for r in rows["prompt"]] == [["open the drawer"]]
    user = [i for i, rec in enumerate(records) if rec.user_qd is not None]
    assert user and [r["tick"] for r in rows["user/qd"]] == user
    texts = [r["TextLog:text"][0] for r in rows["events"]]
    assert sum(t.startswith("mode ") for t in texts) == len(changes)
    n_events = sum(len(rec.events) + len(rec.violations) for rec in records)
    assert len(texts) == len(changes) + n_events  # + no sub-task success in 2 s


def test_plans_are_hand_trajectories_from_the_current_tcp(recorded, env) -> None:
    path, _, _, plans = recorded
    rows, _, _ = read_rrd(path)
    kin = TcpKinematics(env.model)
    guided = [(ev, q) for ev, q in plans if ev.guidance is not None]
    auto = [(ev, q) for ev, q in plans if ev.guidance is None]
    assert guided and auto
    strips = {
        e: [r for r in rows.get(e, []) if "LineStrips3D:strips" in r]
        for e in ("world/plan/vla", "world/plan/guided", "world/plan/user")
    }
    assert len(strips["world/plan/guided"]) == len(strips["world/plan/user"]) == len(guided)
    assert len(strips["world/plan/vla"]) == len(plans)  # AUTO chunks + the unguided ones
    clears = [r for r in rows["world/plan/guided"] if "Clear:is_recursive" in r]
    assert len(clears) == len(auto)  # an AUTO plan removes the stale guided chunk
    tcp_at = {r["tick"]: np.asarray(r["Points3D:positions"][0]) for r in rows["world/tcp"]}
    for (ev, q), row in zip(guided, strips["world/plan/guided"], strict=True):
        pts = np.asarray(row["LineStrips3D:strips"][0])
        assert pts.shape == (16, 3)  # the start and 15 chunk steps
        np.testing.assert_allclose(pts, kin.rollout(q, ev.chunk, 1 / 15), atol=1e-6)
        np.testing.assert_allclose(pts[0], tcp_at[row["tick"]], atol=1e-6)
        assert np.linalg.norm(pts[-1] - pts[0]) > 0.01  # it moves (the user pushes forward)
    for (ev, q), row in zip(
        guided,
        [
            r
            for r in strips["world/plan/vla"]
            if r["tick"] in {rr_["tick"] for rr_ in strips["world/plan/guided"]}
        ],
        strict=True,
    ):
        np.testing.assert_allclose(
            np.asarray(row["LineStrips3D:strips"][0]),
            kin.rollout(q, ev.unguided, 1 / 15),
            atol=1e-6,
        )
    path_rows = rows["world/tcp_path"]
    assert path_rows and len(path_rows[-1]["LineStrips3D:strips"][0]) == TICKS


def test_tcp_kinematics_matches_the_simulation(env) -> None:
    obs, _ = env.reset(seed=3)
    kin = TcpKinematics(env.model)
    site = env.model.site(S.TCP_SITE).id
    np.testing.assert_allclose(
        kin.tcp(obs["joint_position"]), env.data.site_xpos[site], atol=1e-6
    )  # (the observation is float32)
    qd = np.tile([0.0, 0.3, 0.0, -0.2, 0.0, 0.1, 0.0], (5, 1))
    pts = kin.rollout(obs["joint_position"], qd, 0.1)
    np.testing.assert_allclose(pts[-1], kin.tcp(obs["joint_position"] + 0.5 * qd[0]), atol=1e-9)


def _write_run_output(env, out: Path, ticks: int = 20) -> list:
    """What `assistron run` leaves in --out: the JSON-lines log and the dataset episode."""
    from assistron.app import run

    loop = _loop(env)
    writer = run._episode_writer(out / "dataset")
    with (out / "episode_seed0.jsonl").open("w") as fh:
        for _ in range(ticks):
            obs = loop.obs
            images = run._frame_images(obs)  # rendered before the env steps on, as run.py does
            rec = loop.step()
            fh.write(json.dumps(rec.to_dict()) + "\n")
            writer.add_frame(run._frame(obs, images, rec))
    writer.save_episode(task="open the drawer", extras={"seed": 0})
    writer.close()
    return loop.records


def test_replay_episode_from_a_run_folder(env, tmp_path) -> None:
    records = _write_run_output(env, tmp_path)
    log = tmp_path / "episode_seed0.jsonl"
    with log.open("a") as fh:
        fh.write('{"t": 9.9, "mo')  # a run killed mid-line
    out = replay_episode(log, tmp_path / "replay.rrd")
    rows, _, _ = read_rrd(out)
    n = len(records)
    assert [r["tick"] for r in rows["camera/wrist"]] == list(range(n))
    assert _jpeg(rows["camera/exterior"][n - 1]).shape == (224, 224, 3)
    assert len(rows["world/tcp"]) == n  # joint positions from the dataset, FK of the TCP
    p_it = [r for r in records if r.p_it is not None]
    assert len(rows["detector/p_it"]) == len(p_it)
    assert "world/plan/guided" not in rows  # plans are not in the log
    bad = tmp_path / "bad.jsonl"
    bad.write_text(log.read_text().replace("\n", "\nnot json\n", 1))
    with pytest.raises(ValueError, match=r"bad\.jsonl:2"):
        replay_episode(bad, tmp_path / "bad.rrd")


def test_episode_view_command(env, tmp_path, capsys) -> None:
    from assistron.app import cli

    _write_run_output(env, tmp_path, ticks=6)
    assert cli.main(["episode", "view", str(tmp_path), "--no-viewer"]) == 0
    out = tmp_path / "episode_seed0.rrd"
    assert out.stat().st_size > 10_000 and "wrote" in capsys.readouterr().out
    rows, _, _ = read_rrd(out)
    assert len(rows["camera/exterior"]) == 6
    assert cli.main(["episode", "view", str(tmp_path / "missing.jsonl"), "--no-viewer"]) == 2


def test_live_headless_serves_grpc_and_saves(tmp_path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = RerunLogger.live(spawn=False, serve_port=port, save=tmp_path / "live.rrd")
    assert log.url is not None and f":{port}" in log.url
    log.log_tick(
        {
            "t": 0.0,
            "mode": "voice",
            "p_it": None,
            "prompt": "stop",
            "reason": "talk",
            "user_qd": None,
            "action": [0.0] * 8,
            "executed": [0.0] * 8,
        }
    )
    log.close()
    rows, _, _ = read_rrd(tmp_path / "live.rrd")
    assert rows["mode/state"][0]["StateChange:state"] == ["VOICE"]
    assert "detector/p_it" not in rows and "camera/wrist" not in rows


def test_a_taken_port_is_a_clear_error_not_a_crash():
    import socket

    from assistron.errors import ConfigError
    from assistron.viz.rerun_log import RerunLogger

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"127.0.0.1:{port}.*--save-rrd"):
            RerunLogger.live(spawn=False, serve_port=port)


def test_the_spawned_viewer_connects_and_leaves_the_served_port_alone():
    # given the URL alone the viewer hosts its own server on 9876, the port the run serves on;
    # under load it bound first and the run failed with "address in use" (fresh-clone suite
    # beside a busy process)
    from assistron.viz.rerun_log import viewer_command

    url = "rerun+http://127.0.0.1:9876/proxy"
    assert viewer_command("rerun", url) == ["rerun", "--connect", url]
