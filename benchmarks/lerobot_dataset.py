"""Upstream LeRobot (0.7.1) and our recorder: what it reads, and what its own writer guarantees.

    nice .venv/bin/python benchmarks/lerobot_dataset.py [--trials 10] [--out FILE]

1. Round trip: the three recorders (``assistron sim expert``, ``assistron policy record``,
   ``assistron run``) write a dataset each, exactly as
   ``tests/recording/test_lerobot_dataset.py`` does, and
   ``lerobot.datasets.lerobot_dataset.LeRobotDataset`` (pyav backend, local root, offline) reads
   it back: features, fps, frame counts, episode indices, tasks, every numeric
   value and every decoded video frame compared with what was recorded.
2. Crash guarantee: a recorder is SIGKILLed (a) while recording its third episode, (b) at a
   random moment while it saves tiny episodes back to back -- lerobot's writer with its
   defaults, lerobot's writer tuned to the safest settings it offers (one episode per file,
   metadata flushed and parquet writers closed after every episode: private calls), and ours.
   Then each reader opens what is left.
3. Stats: lerobot's writer and ours on the same 3 episodes, against numpy over all frames.
4. Speed: add_frame + save_episode of the same frames (224 px, two cameras) by both writers.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_DATASETS_OFFLINE"] = "1"
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def _module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def round_trip() -> dict:
    import pytest
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from assistron import recording as R

    torch.set_num_threads(1)
    T = _module(ROOT / "tests/recording/test_lerobot_dataset.py", "lerobot_roundtrip")
    out = {}
    tmp = Path(tempfile.mkdtemp(prefix="lerobot_rt_"))
    for name, record in T.RECORDERS.items():
        root = tmp / name
        spy = T.Spy()
        with pytest.MonkeyPatch.context() as mp:
            spy.install(mp)
            t0 = time.perf_counter()
            record(root)
            rec_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        ds = LeRobotDataset(repo_id=f"local/{name}", root=root, video_backend="pyav")
        open_s = time.perf_counter() - t0
        ours = R.EpisodeReader(root)
        vkeys = ours.video_keys
        num_keys = [k for k in ours.features if k not in vkeys]
        numeric_mismatch, pixel_mismatch, mae = 0, 0, []
        i = 0
        t0 = time.perf_counter()
        for ep, (task, frames, _) in enumerate(spy.saved):
            decoded = ours.load_episode(ep, keys=vkeys)
            for t, truth in enumerate(frames):
                item = ds[i]
                ok = int(item["episode_index"]) == ep and int(item["frame_index"]) == t
                ok &= item["task"] == task and int(item["index"]) == i
                for k in num_keys:
                    if k in R.INDEX_KEYS:
                        continue
                    if ours.features[k].dtype == "string":
                        ok &= item[k] == truth[k]
                    else:
                        ok &= bool(
                            np.array_equal(
                                np.asarray(item[k]).reshape(-1), np.asarray(truth[k]).reshape(-1)
                            )
                        )
                numeric_mismatch += not ok
                for k in vkeys:
                    img = (item[k].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                    pixel_mismatch += not np.array_equal(img, decoded[k][t])
                    mae.append(float(np.abs(img.astype(float) - truth[k]).mean()))
                i += 1
        iter_s = time.perf_counter() - t0
        feats_match = all(
            ds.features[k]["dtype"] == f.dtype and tuple(ds.features[k]["shape"]) == f.shape
            for k, f in ours.features.items()
        ) and set(ds.features) == set(ours.features)
        out[name] = {
            "episodes_recorded": len(spy.saved),
            "episodes_lerobot": ds.num_episodes,
            "frames_recorded": sum(len(f) for _, f, _ in spy.saved),
            "frames_lerobot": len(ds),
            "fps": ds.fps,
            "features": sorted(ds.features),
            "features_match": feats_match,
            "tasks_lerobot": list(ds.meta.tasks.index),
            "tasks_recorded": sorted({t for t, _, _ in spy.saved}, key=ours.tasks.index),
            "frames_with_numeric_or_index_mismatch": numeric_mismatch,
            "video_frames_lerobot_vs_ours_not_identical": pixel_mismatch,
            "video_mae_vs_recorded_mean": round(float(np.mean(mae)), 3),
            "video_mae_vs_recorded_max": round(float(np.max(mae)), 3),
            "image_shape": list(ours.features[vkeys[0]].shape),
            "record_s": round(rec_s, 2),
            "lerobot_open_s": round(open_s, 2),
            "lerobot_getitem_ms_per_frame": round(1000 * iter_s / max(i, 1), 2),
        }
        print(f"{name}: {json.dumps(out[name])}", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    return out


_FRAMES = _module(ROOT / "tests/recording/test_recording.py", "rec_frames").FRAMES_SRC

_LEROBOT_CHILD = """
import sys, time
import numpy as np
from lerobot.configs.video import RGBEncoderConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root, mode, what = sys.argv[1:4]
feats = {k: {"dtype": f.dtype, "shape": f.shape, "names": f.names} for k, f in FEATURES.items()}
kw = {}
if mode == "tuned":  # the safest settings lerobot 0.7.1 has: one episode per file, no buffering
    kw = dict(metadata_buffer_size=1, data_files_size_in_mb=1e-9, video_files_size_in_mb=1e-9)
ds = LeRobotDataset.create("local/kill", fps=15, features=feats, root=root, robot_type="franka",
                           rgb_encoder=RGBEncoderConfig(vcodec="h264", g=15, crf=23),
                           encoder_threads=1, **kw)

def lr_frame(ep, t):
    f = make_frame(ep, t)
    f["control_mode"] = np.array([MODES.index(f["control_mode"])], np.int64)
    f["gripper_state"] = np.array([f["gripper_state"]], np.float32)
    f["p_it"] = np.array([f["p_it"]], np.float32)
    f.setdefault("phase", "")
    f["task"] = "open the drawer"
    return f

for ep in range(10_000):
    n = 2 if what == "saving" else (60 if ep == 2 else episode_length(ep))
    for t in range(n):
        ds.add_frame(lr_frame(ep, t))
        if what == "mid" and ep == 2 and t == 50:
            print("READY", flush=True)
            time.sleep(300)
    ds.save_episode(parallel_encoding=False)
    if mode == "tuned":  # private: close both parquet writers so the files get their footers
        ds.writer.close_writer()
        ds.meta._close_writer()
    print(f"SAVED {ep}", flush=True)
    if what == "saving" and ep == 2:
        print("READY", flush=True)
"""

_OURS_CHILD = """
import sys, time
from assistron.recording import EpisodeWriter
root, mode, what = sys.argv[1:4]
w = EpisodeWriter(root, features=FEATURES, video=VIDEO)
for ep in range(10_000):
    n = 2 if what == "saving" else (60 if ep == 2 else episode_length(ep))
    for t in range(n):
        w.add_frame(make_frame(ep, t))
        if what == "mid" and ep == 2 and t == 50:
            print("READY", flush=True)
            time.sleep(300)
    w.save_episode("open the drawer")
    print(f"SAVED {ep}", flush=True)
    if what == "saving" and ep == 2:
        print("READY", flush=True)
"""


def _open_with_both(root: Path) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from assistron.recording import EpisodeReader

    res = {}
    try:
        ds = LeRobotDataset(repo_id="local/kill", root=root, video_backend="pyav")
        if len(ds):
            ds[len(ds) - 1]
        res["lerobot_episodes"] = ds.num_episodes
    except Exception as exc:
        res["lerobot_episodes"] = 0
        res["lerobot_error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"
    try:
        r = EpisodeReader(root)
        for i in range(r.num_episodes):
            r.load_episode(i)
        res["ours_episodes"] = r.num_episodes
    except Exception as exc:
        res["ours_episodes"] = 0
        res["ours_error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"
    return res


def kill_trial(writer: str, mode: str, what: str, delay: float) -> dict:
    root = Path(tempfile.mkdtemp(prefix="kill_")) / "ds"
    code = _FRAMES + "\nMODES = " + repr(tuple("AUTO ASSIST VOICE STOP EXPERT".split())) + "\n"
    code += _LEROBOT_CHILD if writer == "lerobot" else _OURS_CHILD
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(root), mode, what],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    saved = 0
    while True:
        line = proc.stdout.readline().strip()
        if line.startswith("SAVED"):
            saved = int(line.split()[1]) + 1
        if line == "READY":
            break
        if not line and proc.poll() is not None:
            raise RuntimeError(f"{writer}/{mode} child exited before it was ready")
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # episodes whose save had returned when the kill came (a kill during a save may or may not
    # count that episode: >= saved - 0 is the guarantee, anything below loses saved episodes)
    for line in proc.stdout.read().splitlines():
        if line.startswith("SAVED"):
            saved = int(line.split()[1]) + 1
    res = {"saved_before_kill": saved, **_open_with_both(root)}
    shutil.rmtree(root.parent, ignore_errors=True)
    return res


def crash_guarantee(trials: int) -> dict:
    out = {}
    rng = random.Random(0)
    for writer, mode in (("lerobot", "default"), ("lerobot", "tuned"), ("ours", "default")):
        key = f"{writer}_{mode}"
        out[key] = {}
        for what in ("mid", "saving"):
            rows = []
            for _ in range(1 if what == "mid" else trials):
                delay = 0.0 if what == "mid" else rng.uniform(0.0, 0.5)
                rows.append({"delay_s": round(delay, 3), **kill_trial(writer, mode, what, delay)})
            lost = [
                max(0, r["saved_before_kill"] - r[f"{reader}_episodes"])
                for r in rows
                for reader in ("lerobot", "ours")
            ]
            summary = {
                "trials": len(rows),
                "trials_where_lerobot_reads_every_saved_episode": sum(
                    r["lerobot_episodes"] >= r["saved_before_kill"] for r in rows
                ),
                "trials_where_ours_reads_every_saved_episode": sum(
                    r["ours_episodes"] >= r["saved_before_kill"] for r in rows
                ),
                "max_saved_episodes_lost": max(lost),
                "runs": rows,
            }
            out[key][what] = summary
            print(
                f"{key} {what}: {json.dumps({k: v for k, v in summary.items() if k != 'runs'})}",
                flush=True,
            )
    return out


def stats_and_speed() -> dict:
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from assistron.recording import CONTROL_MODES, EpisodeReader, EpisodeWriter

    ns: dict = {}
    exec(_FRAMES, ns)
    lengths = [40, 60, 50]
    frames = [[ns["make_frame"](ep, t) for t in range(n)] for ep, n in enumerate(lengths)]
    tmp = Path(tempfile.mkdtemp(prefix="stats_"))
    t0 = time.perf_counter()
    with EpisodeWriter(tmp / "ours", features=ns["FEATURES"]) as w:
        for ep in frames:
            for f in ep:
                w.add_frame(f)
            w.save_episode("open the drawer")
    ours_s = time.perf_counter() - t0
    feats = {
        k: {"dtype": f.dtype, "shape": f.shape, "names": f.names} for k, f in ns["FEATURES"].items()
    }
    t0 = time.perf_counter()
    enc = RGBEncoderConfig(vcodec="h264", g=15, crf=23)
    ds = LeRobotDataset.create("local/stats", 15, feats, root=tmp / "lerobot", rgb_encoder=enc)
    for ep in frames:
        for f in ep:
            g = dict(f)
            g["control_mode"] = np.array([CONTROL_MODES.index(g["control_mode"])], np.int64)
            g["gripper_state"] = np.array([g["gripper_state"]], np.float32)
            g["p_it"] = np.array([g["p_it"]], np.float32)
            g.setdefault("phase", "")
            ds.add_frame({**g, "task": "open the drawer"})
        ds.save_episode()
    ds.finalize()
    lerobot_s = time.perf_counter() - t0
    ours = EpisodeReader(tmp / "ours").stats
    theirs = json.loads((tmp / "lerobot/meta/stats.json").read_text())
    allf = [f for ep in frames for f in ep]
    exact = {}
    for key in ("action", "observation.state"):
        x = np.stack([f[key] for f in allf]).astype(np.float64)
        exact[key] = {
            "mean": x.mean(0),
            "std": x.std(0),
            "min": x.min(0),
            "max": x.max(0),
            **{
                f"q{round(q * 100):02d}": np.quantile(x, q, axis=0)
                for q in (0.01, 0.10, 0.50, 0.90, 0.99)
            },
        }
    img = np.stack([f["observation.images.exterior"] for f in allf]).astype(np.float64) / 255
    exact["observation.images.exterior"] = {
        "mean": img.mean((0, 1, 2)),
        "std": img.std((0, 1, 2)),
        "q01": np.quantile(img.reshape(-1, 3), 0.01, axis=0, method="inverted_cdf"),
        "q99": np.quantile(img.reshape(-1, 3), 0.99, axis=0, method="inverted_cdf"),
    }
    err = {}
    for key, st in exact.items():
        err[key] = {
            s: {
                "lerobot": float(np.abs(np.ravel(theirs[key][s]) - v).max()),
                "ours": float(np.abs(np.ravel(ours[key][s]) - v).max()),
            }
            for s, v in st.items()
        }
    n = sum(lengths)
    shutil.rmtree(tmp, ignore_errors=True)
    return {
        "stats_max_abs_error_vs_numpy_over_all_frames": err,
        "write_speed": {
            "frames": n,
            "episodes": len(lengths),
            "image_shape": [224, 224, 3],
            "cameras": 2,
            "ours_ms_per_frame": round(1000 * ours_s / n, 2),
            "lerobot_ms_per_frame": round(1000 * lerobot_s / n, 2),
            "note": "lerobot default path: PNG per frame, encode at save_episode (process pool)",
        },
    }


def torchcodec_status() -> dict:
    """What lerobot picks by default here (it falls back to pyav when torchcodec cannot load)."""
    import torchcodec
    from lerobot.datasets.video_utils import get_safe_default_video_backend

    return {
        "torchcodec": torchcodec.__version__,
        "lerobot_default_video_backend": get_safe_default_video_backend(),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10, help="random kills per writer")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/lerobot_dataset.json")
    args = ap.parse_args()
    import lerobot

    from assistron.util.machine import cpu_name

    result = {
        "lerobot": lerobot.__version__,
        "cpu": cpu_name(),
        "video_backend": "pyav",
        **torchcodec_status(),
        "round_trip": round_trip(),
        **stats_and_speed(),
        "crash_guarantee": crash_guarantee(args.trials),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
