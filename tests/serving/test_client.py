"""RemotePolicy (`--policy ws://HOST:PORT`): same chunks as in process, PolicyUnavailableError
within its timeout when the server is slow, killed or gone, and back once the server is."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch
from websockets.sync.server import serve as sync_serve

from assistron.core.interfaces import ChunkPolicy, ChunkRequest, Guidance
from assistron.errors import ConfigError, PolicyUnavailableError
from assistron.policies.registry import make_policy
from assistron.policies.remote import protocol as P
from assistron.policies.remote.client import RemotePolicy, RemoteRequestError, parse_url
from assistron.serving.server import PolicyServer, ServeConfig, ServerThread

PROMPT = "open the drawer"


def request(obs, generator_seed=None, guidance=None, noise=None) -> ChunkRequest:
    gen = None if generator_seed is None else torch.Generator().manual_seed(generator_seed)
    return ChunkRequest(obs.assistron, PROMPT, guidance, 10, noise=noise, generator=gen)


def test_make_policy_ws_gives_the_in_process_chunks(server, policy, obs, helpers):
    remote = make_policy(f"{server.url}?timeout=5")
    assert isinstance(remote, RemotePolicy) and isinstance(remote, ChunkPolicy)
    assert remote.timeout_s == 5.0 and remote.layout == policy.layout
    guidance = Guidance(np.full(7, 0.3), 0.005, blender="posterior", params={"jacobian": "vjp"})
    for g in (None, guidance):
        got = remote.plan(request(obs, 42, g))  # noise drawn locally from the generator
        want = policy.plan(request(obs, 42, g))
        assert got.dtype == np.float64 and got.shape == (15, 8)
        np.testing.assert_array_equal(got, want)
    noise = helpers.noise(9)
    np.testing.assert_array_equal(
        remote.plan(request(obs, noise=noise)), policy.plan(request(obs, noise=noise))
    )
    remote.close()


def test_the_rtc_prefix_and_a_delayed_command_ride_in_the_request(server, policy, obs, helpers):
    """Asynchronous execution through the server: the executing chunk's rest, the delay and
    the command placed after it give the in-process chunk bit for bit."""
    remote = make_policy(f"{server.url}?timeout=5")
    prefix = policy.plan(request(obs, 1))[6:] + 0.05
    noise = helpers.noise(3)
    for g in (None, Guidance(np.full(7, 0.3), 0.005, start=2)):

        def req(g=g):
            return ChunkRequest(
                obs.assistron,
                PROMPT,
                g,
                10,
                noise=noise,
                prefix=prefix,
                inference_delay=2,
                execution_horizon=6,
            )

        np.testing.assert_array_equal(remote.plan(req()), policy.plan(req()))
        plain = policy.plan(request(obs, noise=noise, guidance=g))
        assert not np.array_equal(plain, policy.plan(req()))  # the prefix acted
    remote.close()


def test_spec_options_and_errors_name_the_fix(monkeypatch):
    assert parse_url("ws://gpu-box:8000?timeout=0.5") == ("ws://gpu-box:8000", 0.5)
    monkeypatch.setenv("ASSISTRON_API_KEY", "from-env")
    assert make_policy("ws://127.0.0.1:1").api_key == "from-env"
    assert make_policy("ws://127.0.0.1:1", api_key="given", timeout_s=0.3).timeout_s == 0.3
    for bad, words in [
        ("ws://host:8000?timeout=soon", r"timeout='soon' is not a valid value \(float"),
        (
            "ws://host:8000?retries=3",
            "unknown option .* 'retries'; use timeout, action_space, speed",
        ),
        ("ws://host:8000?action_space=radians", "unknown action space"),
        ("ws://host:8000?speed=0", r"\(0, 1\]"),
        ("ws://host:8000?timeout=-1", "> 0"),
        ("ws://:8000", "ws://HOST:PORT"),
    ]:
        with pytest.raises(ConfigError, match=words):
            make_policy(bad)
    with pytest.raises(ConfigError, match="unknown remote policy option"):
        make_policy("ws://127.0.0.1:1", timeout=1)


def test_no_server_raises_unavailable_at_once_and_backs_off(obs, helpers):
    remote = RemotePolicy(f"ws://127.0.0.1:{helpers.free_port()}", timeout_s=0.5)
    t0 = time.monotonic()
    with pytest.raises(PolicyUnavailableError, match="cannot connect"):
        remote.plan(request(obs, 0))
    with pytest.raises(PolicyUnavailableError, match="next try in"):
        remote.plan(request(obs, 0))  # within the backoff: no new connection attempt
    assert time.monotonic() - t0 < 0.5


class SlowPolicy:
    """The real policy behind a delay on its first call (a stalled GPU, a long GC pause)."""

    def __init__(self, policy, delay_s: float) -> None:
        self.policy, self.layout, self.delays = policy, policy.layout, [delay_s]

    def plan(self, req: ChunkRequest) -> np.ndarray:
        if self.delays:
            time.sleep(self.delays.pop())
        return self.policy.plan(req)


def test_slow_server_times_out_then_recovers(policy, obs, helpers):
    srv = PolicyServer(SlowPolicy(policy, 1.0), ServeConfig(port=0), spec="slow")
    want = policy.plan(request(obs, 1))
    with ServerThread(srv) as thread:
        remote = RemotePolicy(thread.url, timeout_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(PolicyUnavailableError, match=r"no reply within 0.3 s"):
            remote.plan(request(obs, 1))
        assert 0.25 < time.monotonic() - t0 < 0.6
        time.sleep(1.0)  # the slow call ends; the backoff (0.2 s) is over
        np.testing.assert_array_equal(remote.plan(request(obs, 1)), want)  # reconnected
        remote.close()


def test_wrong_api_key_is_reported_as_http_401(policy, obs):
    srv = PolicyServer(policy, ServeConfig(port=0, api_key="k1"), spec="embedded")
    with ServerThread(srv) as thread:
        with pytest.raises(PolicyUnavailableError, match="401"):
            RemotePolicy(thread.url, api_key="k2").plan(request(obs, 0))
        assert RemotePolicy(thread.url, api_key="k1").plan(request(obs, 0)).shape == (15, 8)


def test_refused_request_raises_the_servers_reason(server, obs):
    remote = RemotePolicy(server.url, timeout_s=5)
    bad = Guidance(np.ones((4, 7)), 0.01)  # a per-step command of the wrong horizon
    with pytest.raises(RemoteRequestError, match=r"assistron/guidance/qd must have shape"):
        remote.plan(request(obs, 0, bad))
    assert remote.plan(request(obs, 0)).shape == (15, 8)  # a fresh connection serves again
    remote.close()


def _spawn_cli_server(port: int) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "assistron.app.cli",
        "serve",
        "--policy",
        "embedded",
        "--port",
        str(port),
        "--threads",
        "1",
    ]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_killed_server_mid_episode_raises_quickly_and_recovers_after_restart(policy, obs, helpers):
    port = helpers.free_port()
    proc = _spawn_cli_server(port)  # the real `assistron serve` command
    try:
        helpers.wait_healthy(port)
        remote = make_policy(f"ws://127.0.0.1:{port}", timeout_s=2.0)
        want = policy.plan(request(obs, 5))
        np.testing.assert_allclose(remote.plan(request(obs, 5)), want, atol=1e-5)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        t0 = time.monotonic()
        with pytest.raises(PolicyUnavailableError, match=r"policy server ws://127\.0\.0\.1"):
            remote.plan(request(obs, 5))
        assert time.monotonic() - t0 < remote.timeout_s
    finally:
        proc.kill()
        _, stderr = proc.communicate(timeout=10)
    assert "serving embedded on ws://127.0.0.1" in stderr
    srv = PolicyServer(policy, ServeConfig(port=port), spec="embedded")
    with ServerThread(srv):
        np.testing.assert_array_equal(_plan_when_back(remote, request(obs, 5)), want)
    remote.close()


def _plan_when_back(remote: RemotePolicy, req: ChunkRequest, within_s: float = 10.0):
    """Call ``plan`` as a control loop does, until the server answers again."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            return remote.plan(req)
        except PolicyUnavailableError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1 / 15)


def test_loop_holds_still_while_the_server_is_gone_and_resumes(policy, helpers):
    from assistron.assembly.system import Models, SystemConfig, build_system
    from assistron.control.loop import LoopConfig
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.mapping import axes_from_controls
    from assistron.teleop.person import PersonInput

    port = helpers.free_port()
    config = SystemConfig(
        loop=LoopConfig(method="vla"),
        models=Models(policy=f"ws://127.0.0.1:{port}?timeout=2"),
        render=False,
        prompt=PROMPT,
    )
    idle = [axes_from_controls()] * 200
    thread = ServerThread(PolicyServer(policy, ServeConfig(port=port), spec="embedded")).start()
    system = build_system(config, user=lambda env: PersonInput(ScriptedTeleop(idle)))
    try:
        loop = system.loop
        loop.reset(seed=0)
        before = [loop.step() for _ in range(9)]
        assert sum(r.replanned for r in before) == 2  # chunks at ticks 0 and 8
        assert any(np.any(np.array(r.executed[:7]) != 0) for r in before)
        thread.stop()  # the server goes away mid-chunk
        during = [loop.step() for _ in range(12)]
        assert all(np.all(np.array(r.executed[:7]) == 0) for r in during[7:])  # holds still
        assert any("policy server" in e for e in loop.events)  # and says why
        thread = ServerThread(PolicyServer(policy, ServeConfig(port=port), spec="embedded"))
        thread.start()
        deadline = time.monotonic() + 10.0  # ticks at 15 Hz wall clock, as on the robot
        while not loop.step().replanned:
            assert time.monotonic() < deadline, "the loop did not reconnect"
            time.sleep(1 / 15)
        assert np.any(np.array(loop.records[-1].executed[:7]) != 0)  # moving again
    finally:
        thread.stop()
        system.close()


def test_plain_openpi_server_serves_unguided_chunks_only(obs):
    """A server that speaks openpi's protocol but is not Assistron (empty metadata)."""
    chunk = np.tile(np.linspace(0, 0.7, 8, dtype=np.float32), (15, 1))

    def handler(ws):
        ws.send(P.packb({}))
        for message in ws:
            assert P.unpackb(message)["prompt"] == PROMPT
            ws.send(P.packb({"actions": chunk}))

    with sync_serve(handler, "127.0.0.1", 0) as server:
        threading.Thread(target=server.serve_forever, daemon=True).start()
        url = f"ws://127.0.0.1:{server.socket.getsockname()[1]}?action_space=joint_velocity"
        remote = RemotePolicy(url, timeout_s=5)  # its unit said in the URL (tests/serving/
        assert not remote.is_assistron and remote.layout.horizon == 15  # test_plain_openpi.py)
        np.testing.assert_array_equal(remote.plan(request(obs, 0)), chunk.astype(np.float64))
        with pytest.raises(RemoteRequestError, match="plain openpi server"):
            remote.plan(request(obs, 0, Guidance(np.ones(7))))
        remote.close()
        server.shutdown()


def test_wait_healthy_names_a_dead_server_and_a_silent_port(helpers):
    import subprocess
    import sys

    from assistron.policies.remote.client import healthy, wait_healthy

    port = helpers.free_port()
    assert not healthy(port, timeout_s=0.2)
    with pytest.raises(TimeoutError, match=f"/healthz on 127.0.0.1:{port} within 0.3 s"):
        wait_healthy(port, timeout_s=0.3, poll_s=0.05)
    proc = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    proc.wait()
    with pytest.raises(RuntimeError, match="exited with 3"):
        wait_healthy(port, timeout_s=5.0, proc=proc)
