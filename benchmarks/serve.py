"""Serving benchmark: `assistron serve` on loopback against the same policy in process.

    .venv/bin/python benchmarks/serve.py [--requests 500] [--policy embedded] [--threads 1]

The server is the real command (`assistron serve`, a subprocess with ``--threads`` torch
threads); the in-process policy gets the same number of threads. Each request carries two
224 x 224 x 3 uint8 images, the joints, the prompt and the (15, 32) float32 initial noise.
Latency: ``--requests`` chunks in process and as many through :class:`RemotePolicy` (the
robot loop's client) and through openpi's own client (if installed), interleaved so that a
change of machine load hits every path alike; p50 / p99 and the server overhead (remote minus
in process). Throughput: 1 / 4 / 8 concurrent clients for ``--seconds`` each (the server runs
one inference at a time, so it measures queueing, not parallel speed-up).
Target (issue): server overhead <= 3 ms p50 over in-process inference (embedded backend).
Writes ``benchmarks/results/serve.json``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import torch

from assistron.policies.remote.client import wait_healthy
from assistron.util.files import atomic_write_text
from assistron.util.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
PROMPT = "open the drawer"
TARGET_OVERHEAD_MS = 3.0


def percentiles(times_s: list[float]) -> dict:
    ms = np.asarray(times_s) * 1e3
    return {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
        "n": int(ms.size),
    }


@functools.cache
def observation(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "exterior_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "joint_position": rng.normal(0.0, 0.5, 7),
        "gripper_position": np.array([rng.uniform()]),
    }


def request(seed: int):
    from assistron.core.interfaces import ChunkRequest

    gen = torch.Generator().manual_seed(seed)
    return ChunkRequest(observation(seed % 8), PROMPT, None, 10, generator=gen)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(policy: str, threads: int) -> tuple[subprocess.Popen, str]:
    """`assistron serve --policy POLICY` (or, for ``policy=None``, a zero-work server)."""
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "assistron.app.cli",
        "serve",
        "--policy",
        str(policy),
        "--port",
        str(port),
        "--threads",
        str(threads),
    ]
    if policy is None:
        cmd = [sys.executable, __file__, "--zero-work-server", str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_healthy(port, timeout_s=120.0)
    return proc, f"ws://127.0.0.1:{port}"


class ZeroWorkPolicy:
    """Answers every chunk with zeros at once: what is left is the protocol's own cost."""

    def __init__(self) -> None:
        from assistron.core.interfaces import ActionLayout

        self.layout = ActionLayout()

    def plan(self, request) -> np.ndarray:
        return np.zeros((self.layout.horizon, self.layout.executed_dims))


def serve_zero_work(port: int) -> int:
    import asyncio

    from assistron.serving.server import PolicyServer, ServeConfig

    asyncio.run(PolicyServer(ZeroWorkPolicy(), ServeConfig(port=port), "zero-work").serve())
    return 0


def protocol_only(n: int) -> dict:
    """RemotePolicy round trips to a zero-work server: in a subprocess (as deployed) and in a
    thread of this process (no second process to wake up)."""
    from assistron.policies.remote.client import RemotePolicy
    from assistron.serving.server import PolicyServer, ServeConfig, ServerThread

    def run(url: str) -> dict:
        remote, times = RemotePolicy(url, timeout_s=30.0), []
        for i in range(-10, n):
            req = request(i)
            t0 = time.perf_counter()
            remote.plan(req)
            if i >= 0:
                times.append(time.perf_counter() - t0)
        remote.close()
        return percentiles(times)

    proc, url = start_server(None, 1)
    try:
        out = {"subprocess": run(url)}
    finally:
        proc.terminate()
        proc.wait(10)
    with ServerThread(PolicyServer(ZeroWorkPolicy(), ServeConfig(port=0))) as thread:
        out["same_process_thread"] = run(thread.url)
    return out


def openpi_call(url: str):
    """A timed call of openpi's own client, or None if it is not installed."""
    try:
        from openpi_client.websocket_client_policy import WebsocketClientPolicy
    except ImportError:
        return None
    from assistron.policies.remote import protocol as P

    client = WebsocketClientPolicy(url)

    def call(seed: int) -> tuple[float, float]:
        req = request(seed)
        msg = P.encode_observation(req.observation, PROMPT)
        msg[P.NOISE] = torch.randn((15, 32), generator=req.generator).numpy()
        t0 = time.perf_counter()
        reply = client.infer(msg)
        return time.perf_counter() - t0, reply["server_timing"]["infer_ms"] * 1e-3

    return call


def timed_paths(local, remote, url: str) -> dict:
    """name -> call(seed) -> (round trip s, server-side inference s or None)."""

    def in_process(seed: int) -> tuple[float, None]:
        req = request(seed)
        t0 = time.perf_counter()
        local.plan(req)
        return time.perf_counter() - t0, None

    def remote_policy(seed: int) -> tuple[float, float]:
        req = request(seed)
        t0 = time.perf_counter()
        remote.plan(req)
        return time.perf_counter() - t0, remote.last_server_timing["infer_ms"] * 1e-3

    paths = {"in_process": in_process, "remote_policy": remote_policy}
    openpi = openpi_call(url)
    if openpi is not None:
        paths["openpi_client"] = openpi
    return paths


def latency(paths: dict, n: int) -> dict:
    """``n`` timed calls of every path (after 10 warm-up rounds), interleaved, the order
    rotated every round so that no path always follows another."""
    names = list(paths)
    times: dict[str, list[float]] = {k: [] for k in names}
    infer: dict[str, list[float]] = {k: [] for k in names if k != "in_process"}
    for i in range(-10, n):
        k = i % len(names)
        for name in names[k:] + names[:k]:
            elapsed, server = paths[name](i)
            if i >= 0:
                times[name].append(elapsed)
                if server is not None:
                    infer[name].append(server)
    out = {name: percentiles(t) for name, t in times.items()}
    out["server_side_inference"] = percentiles(infer["remote_policy"])
    return {"latency": out, "paired": times, "server_infer": infer}


def overhead(times: dict[str, list[float]], infer: dict[str, list[float]]) -> dict:
    """Remote minus in process, and round trip minus the server's own inference time (the
    serving cost measured within each request, immune to the two processes' speeds)."""
    local = np.asarray(times["in_process"])
    out = {}
    for name in ("remote_policy", "openpi_client"):
        if name in times:
            remote = np.asarray(times[name])
            out[name] = {
                "round_trip_minus_server_inference_p50_ms": float(
                    1e3 * np.median(remote - np.asarray(infer[name]))
                ),
                "p50_difference_ms": float(1e3 * (np.median(remote) - np.median(local))),
                "median_paired_difference_ms": float(1e3 * np.median(remote - local)),
                "p99_difference_ms": float(
                    1e3 * (np.percentile(remote, 99) - np.percentile(local, 99))
                ),
            }
    return out


def throughput(url: str, clients: int, seconds: float) -> dict:
    """``clients`` RemotePolicy threads in a closed loop for ``seconds``."""
    from assistron.policies.remote.client import RemotePolicy

    policies = [RemotePolicy(url, timeout_s=30.0) for _ in range(clients)]
    for p in policies:
        p.plan(request(0))  # connect and warm up
    times: list[float] = []
    lock, stop = threading.Lock(), time.perf_counter() + seconds

    def run(p, k: int) -> None:
        i = k
        while time.perf_counter() < stop:
            req = request(i)
            t0 = time.perf_counter()
            p.plan(req)
            with lock:
                times.append(time.perf_counter() - t0)
            i += clients

    t0 = time.perf_counter()
    threads = [threading.Thread(target=run, args=(p, k)) for k, p in enumerate(policies)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    for p in policies:
        p.close()
    lat = percentiles(times)
    return {
        "clients": clients,
        "requests": len(times),
        "seconds": wall,
        "requests_per_s": len(times) / wall,
        "latency_p50_ms": lat["p50_ms"],
        "latency_p99_ms": lat["p99_ms"],
    }


def payload_bytes() -> dict:
    """Bytes on the wire of one request (as RemotePolicy encodes it) and one reply."""
    from assistron.policies.remote import protocol as P

    req = request(0)
    msg = P.encode_observation(req.observation, PROMPT)
    msg[P.NUM_STEPS] = 10
    msg[P.NOISE] = torch.randn((15, 32), generator=req.generator).numpy()
    msg = P.packb(msg)
    reply = P.packb(
        {
            "actions": np.zeros((15, 8), np.float32),
            "server_timing": {"infer_ms": 1.0, "prev_total_ms": 1.0},
        }
    )
    return {"request": len(msg), "reply": len(reply)}


def target(over: dict) -> dict:
    """The issue's target on both measures of the overhead (RemotePolicy, the loop's client)."""
    v = over["remote_policy"]
    worst = max(v["p50_difference_ms"], v["round_trip_minus_server_inference_p50_ms"])
    return {
        "overhead_p50_ms_max": TARGET_OVERHEAD_MS,
        "worst_measure_ms": worst,
        "met": worst <= TARGET_OVERHEAD_MS,
    }


def print_table(result: dict) -> None:
    print(
        f"\nServing on loopback ({result['hardware']['cpu']}, "
        f"load {result['hardware']['loadavg_start']})"
    )
    print(
        f"  payload: request {result['payload_bytes']['request']} B, "
        f"reply {result['payload_bytes']['reply']} B"
    )
    print(f"  {'path':22s} {'p50 ms':>9s} {'p99 ms':>9s} {'mean ms':>9s}")
    for name, v in result["latency_ms"].items():
        print(f"  {name:22s} {v['p50_ms']:9.2f} {v['p99_ms']:9.2f} {v['mean_ms']:9.2f}")
    for name, v in result["overhead_ms"].items():
        print(
            f"  overhead {name:13s} p50 {v['p50_difference_ms']:+.2f} ms, paired median "
            f"{v['median_paired_difference_ms']:+.2f} ms, p99 {v['p99_difference_ms']:+.2f} ms; "
            f"round trip - server inference p50 "
            f"{v['round_trip_minus_server_inference_p50_ms']:.2f} ms"
        )
    for name, v in result["protocol_only_round_trip_ms"].items():
        print(f"  zero-work server, {name:20s} p50 {v['p50_ms']:.2f} ms, p99 {v['p99_ms']:.2f} ms")
    print(
        f"  target p50 overhead <= {TARGET_OVERHEAD_MS} ms: "
        f"{'met' if result['target']['met'] else 'NOT met'}"
    )
    print(f"  {'clients':>8s} {'req/s':>8s} {'p50 ms':>9s} {'p99 ms':>9s}")
    for row in result["throughput"]:
        print(
            f"  {row['clients']:8d} {row['requests_per_s']:8.1f} {row['latency_p50_ms']:9.1f} "
            f"{row['latency_p99_ms']:9.1f}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=500)
    parser.add_argument("--policy", default="embedded")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=8.0, help="per throughput setting")
    parser.add_argument("--clients", default="1,4,8")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/serve.json")
    parser.add_argument("--zero-work-server", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.zero_work_server is not None:
        return serve_zero_work(args.zero_work_server)
    torch.set_num_threads(args.threads)
    from assistron.policies.registry import make_policy
    from assistron.policies.remote.client import RemotePolicy

    load_start = os.getloadavg()
    local = make_policy(args.policy)
    proc, url = start_server(args.policy, args.threads)
    try:
        remote = RemotePolicy(url, timeout_s=30.0)
        lat = latency(timed_paths(local, remote, url), args.requests)
        clients = [int(c) for c in args.clients.split(",")]
        rows = [throughput(url, c, args.seconds) for c in clients]
        remote.close()
    finally:
        proc.terminate()
        proc.wait(10)
    protocol = protocol_only(args.requests)
    over = overhead(lat["paired"], lat["server_infer"])
    result = {
        "hardware": {
            "cpu": cpu_name(),
            "cores": os.cpu_count(),
            "loadavg_start": [round(x, 2) for x in load_start],
            "loadavg_end": [round(x, 2) for x in os.getloadavg()],
        },
        "setup": {
            "policy": args.policy,
            "torch_threads": args.threads,
            "transport": "loopback",
            "server": "`assistron serve` subprocess",
            "num_steps": 10,
            "request": "2 x 224x224x3 uint8 images, joints, gripper, prompt, (15, 32) "
            "float32 noise",
            "requests_per_path": args.requests,
        },
        "payload_bytes": payload_bytes(),
        "latency_ms": lat["latency"],
        "overhead_ms": over,
        "protocol_only_round_trip_ms": protocol,
        "target": target(over),
        "throughput": rows,
    }
    print_table(result)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
