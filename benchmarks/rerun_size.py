"""Size of a Rerun recording of the loop per minute of simulated time, by image encoding.

    nice .venv/bin/python benchmarks/rerun_size.py [--seconds 20] [--policy embedded]
        [--keep DIR] [--screenshot docs/img/rerun.png --tick 95]
        [--out benchmarks/results/rerun.json]

One real run of the shared-autonomy loop (MuJoCo table, both cameras at 224 x 224, the shipped
embedded policy and interaction detector by default, a scripted gamepad that takes over twice)
is logged at the same time by several :class:`~assistron.viz.RerunLogger` s to ``.rrd`` files
that differ only in how the camera images are stored: raw RGB, JPEG at quality 95 / 85 / 75,
and no images at all (everything else). Prints a table of MB per minute of simulated time and
the logging cost per tick, and writes the JSON. ``--screenshot`` renders the Rerun viewer
(headless, software Vulkan is enough) on the JPEG-85 recording at ``--tick`` and saves a PNG
small enough for the docs.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"raw": None, "jpeg95": 95, "jpeg85": 85, "jpeg75": 75, "no_images": 85}


def _user_frames():
    from assistron.teleop.mapping import axes_from_controls as pad

    idle = pad()
    return (
        [idle] * 45
        + [pad(left=(0.0, 1.0))] * 30
        + [pad(left=(0.7, 0.0))] * 20
        + [idle] * 30
        + [pad(pressed=("a",))] * 3
        + [idle] * 60
        + [pad(left=(0.0, -1.0))] * 25
        + [pad(right_trigger=0.8)] * 15
    )


def _policy(name: str):
    if name == "embedded":
        from assistron.assembly.system import load_detector, load_policy

        return load_policy("embedded"), load_detector(None)
    from assistron.core.interfaces import ActionLayout
    from assistron.core.priors import gaussian_prior
    from assistron.policies.base import FlowChunkPolicy

    class GaussianPolicy(FlowChunkPolicy):
        layout = ActionLayout(horizon=15, action_dim=32, executed_dims=8)

        def __init__(self) -> None:
            mean = torch.zeros(15, 32, dtype=torch.float64)
            mean[:, 0], mean[:, 7] = 0.2, 1.0
            self.prior = gaussian_prior(mean, 0.05, shape=(15, 32))

        def encode(self, observation, prompt=None):
            return prompt

        def velocity_fn(self, features):
            return self.prior.velocity

        def sample_noise(self, batch=None, generator=None):
            return torch.randn(15, 32, dtype=torch.float64, generator=generator)

        def unnormalize(self, chunk):
            return chunk[..., :8]

    class ConstantDetector:
        def predict(self, wrist_image, gripper_open):
            return 0.9

    return GaussianPolicy(), ConstantDetector()


def record(seconds: float, policy_name: str, out_dir: Path) -> dict:
    from assistron.control.loop import LoopConfig, SharedAutonomyLoop
    from assistron.sim import scene as S
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.robot import SimRobot
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.ik import IKConfig, TwistIK
    from assistron.teleop.person import PersonInput
    from assistron.viz import RerunLogger

    env = SceneRecoveryEnv(EnvConfig(image_size=224))
    ik = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="dls")
    policy, detector = _policy(policy_name)
    user = PersonInput(ScriptedTeleop(_user_frames()))
    loop = SharedAutonomyLoop(
        SimRobot(env),
        policy,
        detector,
        user,
        ik,
        config=LoopConfig(seed=0),
        prompt="open the drawer",
    )
    loop.reset(seed=0)
    loggers, handlers, cost = {}, [], dict.fromkeys(VARIANTS, 0.0)
    for name, quality in VARIANTS.items():
        log = RerunLogger.to_file(out_dir / f"{name}.rrd", jpeg_quality=quality)
        log.attach(loop, env)
        handlers.append((name, loop.on_plan))
        loggers[name] = log

    def fan_out(event) -> None:
        for name, h in handlers:
            t0 = time.perf_counter()
            h(event)
            cost[name] += time.perf_counter() - t0

    loop.on_plan = fan_out
    ticks = round(seconds * loop.config.control_hz)
    modes: dict[str, int] = {}
    plans = 0
    for _ in range(ticks):
        obs = loop.obs
        pre = {k: np.array(obs[k]) for k in ("exterior_image", "wrist_image", "joint_position")}
        xpos = np.asarray([env.data.xpos[i] for _, i in loggers["raw"]._bodies])
        rec = loop.step()
        plans += rec.replanned
        modes[rec.mode.value] = modes.get(rec.mode.value, 0) + 1
        for name, log in loggers.items():
            o = pre if name != "no_images" else {"joint_position": pre["joint_position"]}
            log._xpos = xpos  # the objects before the step, as RerunLogger.step does
            t0 = time.perf_counter()
            log.log_tick(rec, o)
            cost[name] += time.perf_counter() - t0
    for log in loggers.values():
        log.close()
    env.close()
    minutes = ticks / loop.config.control_hz / 60.0
    rows = {}
    for name, quality in VARIANTS.items():
        size = (out_dir / f"{name}.rrd").stat().st_size
        rows[name] = {
            "jpeg_quality": None if name == "raw" else quality,
            "images": name != "no_images",
            "bytes": size,
            "MB_per_min_sim": round(size / 1e6 / minutes, 3),
            "log_ms_per_tick": round(1000 * cost[name] / ticks, 2),
        }
    return {
        "ticks": ticks,
        "sim_seconds": ticks / loop.config.control_hz,
        "modes": modes,
        "replans": plans,
        "variants": rows,
    }


def screenshot(rrd: Path, png: Path, tick: int) -> dict:
    """The Rerun viewer (headless; lavapipe is enough) on ``rrd`` at ``tick``, as a PNG."""
    import rerun as rr
    from PIL import Image

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = Path(sys.executable).parent / "rerun"
    viewer = rr.Viewer.spawn(
        headless=True, port=port, executable_path=str(exe), extra_args=["--window-size", "1600x900"]
    )
    try:
        viewer.open(str(rrd))
        time.sleep(3.0)
        viewer.set_time("tick", sequence=tick, play_state="paused")
        time.sleep(3.0)
        raw = png.with_suffix(".raw.png")
        viewer.save_screenshot(str(raw))
    finally:
        viewer.quit()
    img = Image.open(raw).convert("RGB")
    img = img.resize((1600, 900), Image.LANCZOS) if img.size != (1600, 900) else img
    png.parent.mkdir(parents=True, exist_ok=True)
    img.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        png, optimize=True
    )
    raw.unlink()
    return {
        "path": str(png.relative_to(ROOT)) if png.is_relative_to(ROOT) else str(png),
        "tick": tick,
        "bytes": png.stat().st_size,
        "renderer": os.environ.get("WGPU_BACKEND", "vulkan (default)"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds to record")
    ap.add_argument("--policy", choices=("embedded", "gaussian"), default="embedded")
    ap.add_argument("--keep", type=Path, default=None, help="keep the .rrd files in DIR")
    ap.add_argument("--screenshot", type=Path, default=None, help="viewer PNG of jpeg85.rrd")
    ap.add_argument("--tick", type=int, default=95, help="time cursor of the screenshot")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/rerun.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    import rerun as rr

    from assistron.util.machine import cpu_name

    out_dir = args.keep or Path(tempfile.mkdtemp(prefix="rerun_size_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    res = record(args.seconds, args.policy, out_dir)
    print(
        f"{res['ticks']} ticks ({res['sim_seconds']:.0f} s simulated), modes {res['modes']}, "
        f"{res['replans']} plans; both cameras 224 x 224"
    )
    print(f"{'images':<12} {'MB/min sim':>10} {'ms/tick':>8}")
    for name, row in res["variants"].items():
        print(f"{name:<12} {row['MB_per_min_sim']:>10.2f} {row['log_ms_per_tick']:>8.2f}")
    result = {
        "rerun_sdk": rr.__version__,
        "cpu": cpu_name(),
        "policy": args.policy,
        "image_shape": [224, 224, 3],
        "cameras": 2,
        **res,
    }
    if args.screenshot is not None:
        result["screenshot"] = screenshot(out_dir / "jpeg85.rrd", args.screenshot, args.tick)
        print(f"wrote {args.screenshot} ({result['screenshot']['bytes'] / 1e3:.0f} kB)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
