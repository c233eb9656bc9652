"""Loop benchmark: per-component latency of the shared-autonomy loop and its control rate.

    .venv/bin/python benchmarks/loop.py [--steps 300] [--policy CKPT] [--detector PATH]

Components, each timed in the same run on this machine's CPU threads: one 10-step policy chunk
(unguided, identity-guided, VJP-guided), the guidance term alone, one detector frame, one IK
solve (mink and damped least squares), one sim step with both cameras rendered, one safety
filter call; then the whole loop (AUTO with 8-step open-loop chunks, and ASSIST with a user
command re-planned every 2 steps) as ticks per second. Latency does not depend on training,
so without checkpoints the default architectures run with fresh weights (said in the JSON).
Target (issue): >= 60 ticks/s, 4x the paper's 15 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]


def timeit(fn, reps: int, warmup: int = 3) -> dict:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return {
        "median_ms": 1e3 * statistics.median(times),
        "p90_ms": 1e3 * times[int(0.9 * (len(times) - 1))],
        "reps": reps,
    }


LOOP_CASES = (
    # label, user twist scale, detector every tick, execution
    ("auto (VLA, 8-step open loop, detector every tick)", 0.0, True, "sync"),
    ("assist (posterior guidance, re-plan every 2 ticks)", 0.3, True, "sync"),
    ("auto (detector only when it can change the mode)", 0.0, False, "sync"),
    ("assist (detector only when it can change the mode)", 0.3, False, "sync"),
    # what `assistron run` does: asynchronous execution (real-time chunking), the planner in
    # its own thread beside the tick (its CPU time is not the tick's: ticks/s is the control
    # thread's rate, unpaced, with the planner competing for the same two cores)
    ("auto, async (assistron run)", 0.0, False, "async"),
    ("assist, async (assistron run)", 0.3, False, "async"),
)


def loop_rate(env, policy, detector, user, ik, prompt, every, execution, args) -> dict:
    """Ticks per second of the whole loop, unpaced, ``args.steps`` ticks after one warm tick;
    async: the planner thread's chunks counted too (``chunks_per_s``)."""
    from assistron.control.loop import LoopConfig, SharedAutonomyLoop
    from assistron.sim.robot import SimRobot

    env.reset(seed=1)
    config = LoopConfig(detector_every_step=every, execution=execution)
    loop = SharedAutonomyLoop(SimRobot(env), policy, detector, user, ik, config, prompt=prompt)
    try:
        loop.reset(seed=1)
        loop.step()
        plans = 0
        t0 = time.perf_counter()
        for _ in range(args.steps):
            plans += bool(loop.step().replanned)
            if loop.done:
                loop.reset(seed=1)
        dt = time.perf_counter() - t0
    finally:
        loop.close()
    return {
        "ticks_per_s": args.steps / dt,
        "ms_per_tick": 1e3 * dt / args.steps,
        "execution": execution,
        "chunks_per_s": plans / dt,
    }


def main(argv: list[str] | None = None) -> int:
    from assistron.assembly.system import load_detector, load_policy
    from assistron.control.safety import SafetyFilter
    from assistron.core.flow import sample
    from assistron.core.guidance import Measurement, guided_sample
    from assistron.core.interfaces import UserInput
    from assistron.core.measurement import user_measurement
    from assistron.sim import scene as S
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.teleop.ik import IKConfig, TwistIK

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--reps", type=int, default=60)
    parser.add_argument("--steps", type=int, default=300, help="loop ticks per mode")
    parser.add_argument("--policy", default=None, help="policy spec (default: shipped)")
    parser.add_argument("--detector", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/loop.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())

    policy = load_policy(args.policy)
    detector = load_detector(args.detector)
    env = SceneRecoveryEnv(EnvConfig())
    obs, _ = env.reset(seed=0)
    prompt = "put the grape in the drawer"
    features = policy.encode(obs, prompt)
    velocity = policy.velocity_fn(features)
    qd = np.array([0.1, -0.05, 0.0, 0.08, 0.0, 0.05, 0.0])
    u, sigma = user_measurement(qd, normalizer=policy.processor.action_stats)
    noise = policy.sample_noise()
    m = Measurement.make(u, sigma)
    ik_mink = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="mink")
    ik_dls = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="dls")
    twist = np.array([0.05, 0.0, -0.03, 0.0, 0.0, 0.1])
    safety = SafetyFilter()
    q = np.asarray(obs["joint_position"], float)
    cmd = np.concatenate([qd, [0.0]])
    wrist = obs["wrist_image"]

    def step_env():
        env.step(np.zeros(8, np.float32))

    def safe():
        safety.heartbeat(0.0)
        safety.filter(cmd, q, np.zeros(7), 0.0)

    r = args.reps
    comp = {
        "policy_encode (prefix, once per plan)": timeit(lambda: policy.encode(obs, prompt), r),
        "policy_chunk_unguided (encode + 10 steps)": timeit(
            lambda: sample(policy.velocity_fn(policy.encode(obs, prompt)), noise, 10), r
        ),
        "policy_chunk_identity_guided": timeit(
            lambda: guided_sample(
                policy.velocity_fn(policy.encode(obs, prompt)), noise, u, sigma, 10
            ),
            r,
        ),
        "policy_chunk_vjp_guided": timeit(
            lambda: guided_sample(
                policy.velocity_fn(policy.encode(obs, prompt)), noise, u, sigma, 10, jacobian="vjp"
            ),
            max(10, r // 3),
        ),
        "velocity_eval (one Euler step)": timeit(lambda: velocity(noise, 0.5), r),
        "guidance_term (one step)": timeit(lambda: 5.0 * m.residual(noise, 0.5), r),
        "detector_frame": timeit(lambda: detector.predict(wrist, True), r),
        "ik_mink": timeit(lambda: ik_mink.solve(env.data.qpos, twist), r),
        "ik_dls": timeit(lambda: ik_dls.solve(env.data.qpos, twist), r),
        "sim_step_both_cameras": timeit(step_env, r),
        "safety_filter": timeit(safe, r),
    }

    class Still:
        def __init__(self, twist):
            self.twist = np.asarray(twist, dtype=float)

        def read(self, observation, now, mode=None):
            return UserInput(twist=self.twist)

    rates = {}
    for label, user_twist, every, execution in LOOP_CASES:
        rates[label] = loop_rate(
            env,
            policy,
            detector,
            Still(user_twist * twist),
            ik_mink,
            prompt,
            every,
            execution,
            args,
        )

    print(f"\nLoop components on {args.threads} threads ({cpu_name()})")
    for k, v in comp.items():
        print(f"  {k:45s} {v['median_ms']:8.3f} ms (p90 {v['p90_ms']:.3f})")
    print("Whole loop:")
    for k, v in rates.items():
        print(f"  {k:55s} {v['ticks_per_s']:7.1f} ticks/s ({v['ms_per_tick']:.1f} ms)")
    result = {
        "hardware": {
            "cpu": cpu_name(),
            "torch_threads": args.threads,
            "logical_cpus": os.cpu_count(),
            "torch": torch.__version__,
            "load_average_1min_at_end": os.getloadavg()[0],
        },
        "models": {
            "policy": args.policy or "embedded (shipped)",
            "detector": str(args.detector or "shipped"),
            "policy_params": sum(p.numel() for p in policy.model.parameters()),
        },
        "components": comp,
        "loop": rates,
        "target_ticks_per_s": 60,
        "load_average_before": load_before,
        "env": "both cameras at 224 px rendered every tick (assistron run records by default)",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
