"""`assistron serve` through openpi's own, unmodified client (openpi_client 0.1.2)."""

from __future__ import annotations

import http.client
import threading

import numpy as np
import pytest
import websockets.sync.client as wsc
from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.exceptions import ConnectionClosed, InvalidStatus

from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.serving.server import PolicyServer, ServeConfig, ServerThread

# openpi_client 0.1.2 calls websockets' connect() outside a `with` block (its own code)
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")


def openpi(server, **kw) -> WebsocketClientPolicy:
    return WebsocketClientPolicy("127.0.0.1", server.port, **kw)


def with_noise(droid: dict, seed: int, helpers) -> dict:
    return {**droid, "assistron/noise": helpers.noise(seed).numpy()}


def test_openpi_client_gets_a_droid_chunk_and_the_layout(server, obs):
    client = openpi(server)
    meta = client.get_server_metadata()
    assert meta["server"] == "assistron" and meta["protocol_version"] == 1
    assert meta["policy"] == "embedded"
    assert meta["layout"] == {"horizon": 15, "action_dim": 32, "executed_dims": 8, "fps": 15.0}
    reply = client.infer(obs.droid)  # the five DROID keys only: plain unguided inference
    actions = reply["actions"]
    assert actions.shape == (15, 8) and actions.dtype == np.float32
    assert np.all(np.isfinite(actions))
    assert reply["server_timing"]["infer_ms"] > 0
    assert "prev_total_ms" in client.infer(obs.droid)["server_timing"]  # as openpi's server


def test_unguided_request_with_noise_equals_in_process_plan_exactly(server, policy, obs, helpers):
    expected = helpers.local_plan(policy, obs, seed=7)
    got = openpi(server).infer(with_noise(obs.droid, 7, helpers))["actions"]
    np.testing.assert_array_equal(got.astype(np.float64), expected)


def test_guided_request_moves_the_chunk_toward_the_command(server, policy, obs, helpers):
    qd = np.array([0.6, -0.4, 0.5, -0.5, 0.4, 0.6, -0.6])
    client = openpi(server)
    base = with_noise(obs.droid, 3, helpers)
    unguided = client.infer(base)["actions"][:, :7]
    guided = client.infer(
        {**base, "assistron/guidance/qd": qd, "assistron/guidance/variance": 0.005}
    )["actions"]
    err_unguided = np.abs(unguided - qd).mean()
    err_guided = np.abs(guided[:, :7] - qd).mean()
    assert err_guided < 0.5 * err_unguided, (err_guided, err_unguided)
    expected = helpers.local_plan(policy, obs, 3, Guidance(qd, 0.005))  # the same fusion
    np.testing.assert_array_equal(guided.astype(np.float64), expected)


def test_blender_params_gripper_and_per_step_command_reach_the_policy(server, obs, helpers):
    qd = np.linspace(-0.3, 0.3, 15)[:, None] * np.ones(7)  # (H, 7): one command per step
    reply = openpi(server).infer(
        {
            **with_noise(obs.droid, 1, helpers),
            "assistron/guidance/qd": qd,
            "assistron/guidance/gripper": 1.0,
            "assistron/guidance/blender": "linear",
            "assistron/guidance/params": {"alpha": 1.0},  # alpha = 1: the command replaces the VLA
            "assistron/num_steps": 4,
        }
    )
    np.testing.assert_allclose(reply["actions"][:, :7], qd, atol=1e-4)
    np.testing.assert_allclose(reply["actions"][:, 7], 1.0, atol=1e-4)


def test_seed_key_makes_requests_reproducible(server, obs):
    client = openpi(server)
    a = client.infer({**obs.droid, "assistron/seed": 11})["actions"]
    b = client.infer({**obs.droid, "assistron/seed": 11})["actions"]
    c = client.infer({**obs.droid, "assistron/seed": 12})["actions"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_healthz_answers_200(server):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    conn.request("GET", "/healthz")
    resp = conn.getresponse()
    assert resp.status == 200 and resp.read() == b"OK\n"


def test_api_key_is_enforced_at_the_handshake(policy, obs):
    srv = PolicyServer(policy, ServeConfig(port=0, api_key="s3cret"), spec="embedded")
    with ServerThread(srv) as thread:
        for key in (None, "wrong"):
            with pytest.raises(InvalidStatus) as info:
                openpi(thread, api_key=key)
            assert info.value.response.status_code == 401
            assert b"Api-Key" in info.value.response.body
        reply = openpi(thread, api_key="s3cret").infer(obs.droid)
        assert reply["actions"].shape == (15, 8)
        conn = http.client.HTTPConnection("127.0.0.1", thread.port, timeout=5)
        conn.request("GET", "/healthz")  # health checks need no key
        assert conn.getresponse().status == 200


def test_several_clients_at_once_each_get_their_own_chunk(server, policy, helpers):
    observations = [helpers.Obs(seed) for seed in range(4)]
    expected = [helpers.local_plan(policy, o, 20 + i) for i, o in enumerate(observations)]
    results: dict[int, list[np.ndarray]] = {}
    barrier = threading.Barrier(4)

    def client(i: int) -> None:
        c = openpi(server)
        barrier.wait()
        msg = with_noise(observations[i].droid, 20 + i, helpers)
        results[i] = [c.infer(msg)["actions"] for _ in range(3)]

    threads = [threading.Thread(target=client, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sorted(results) == [0, 1, 2, 3]
    for i, replies in results.items():
        for actions in replies:
            np.testing.assert_array_equal(actions.astype(np.float64), expected[i])


# ------------------------------------------------------------------------- malformed input
def _valid(obs, helpers) -> dict:
    return with_noise(obs.droid, 5, helpers)


def _raw_ndarray(dtype: str, shape: list, data: bytes) -> dict:
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


def _bad_messages(obs, helpers):
    """(case, frame to send, words the error must contain)."""
    v = _valid(obs, helpers)

    def pack(**changes) -> bytes:
        msg = {**v, **changes}
        return msgpack_numpy.packb({k: x for k, x in msg.items() if x is not _DROP})

    img = "observation/wrist_image_left"
    return [
        ("not msgpack", b"\xc1\xc1garbage", "not valid msgpack"),
        ("text frame", "hello", "text frame"),
        ("not a dict", msgpack_numpy.packb([1, 2, 3]), "must be a dict"),
        ("huge list", msgpack_numpy.packb({"x": list(range(5000))}), "max_array_len"),
        ("missing key", pack(**{img: _DROP}), img),
        ("wrong joints", pack(**{"observation/joint_position": np.zeros(6)}), "shape (7,)"),
        ("NaN joints", pack(**{"observation/joint_position": np.full(7, np.nan)}), "NaN"),
        ("small image", pack(**{img: np.zeros((100, 100, 3), np.uint8)}), "(224, 224, 3) uint8"),
        ("float image", pack(**{img: np.zeros((224, 224, 3), np.float32)}), "uint8"),
        ("empty prompt", pack(prompt=""), "prompt"),
        (
            "unknown blender",
            pack(
                **{
                    "assistron/guidance/qd": np.ones(7),
                    "assistron/guidance/blender": "magic",
                }
            ),
            "blender",
        ),
        (
            "unknown jacobian",
            pack(
                **{
                    "assistron/guidance/qd": np.ones(7),
                    "assistron/guidance/jacobian": "exact",
                }
            ),
            "jacobian",
        ),
        ("guidance without qd", pack(**{"assistron/guidance/variance": 0.1}), "without"),
        (
            "negative variance",
            pack(
                **{
                    "assistron/guidance/qd": np.ones(7),
                    "assistron/guidance/variance": -1.0,
                }
            ),
            "variance",
        ),
        ("NaN command", pack(**{"assistron/guidance/qd": np.full(7, np.inf)}), "NaN or Inf"),
        (
            "gripper > 1",
            pack(**{"assistron/guidance/qd": np.ones(7), "assistron/guidance/gripper": 3.0}),
            "gripper",
        ),
        ("zero steps", pack(**{"assistron/num_steps": 0}), "num_steps"),
        ("float steps", pack(**{"assistron/num_steps": 2.5}), "num_steps"),
        ("too many steps", pack(**{"assistron/num_steps": 10**6}), "num_steps"),
        ("noise shape", pack(**{"assistron/noise": np.zeros((15, 8), np.float32)}), "noise"),
        ("NaN noise", pack(**{"assistron/noise": np.full((15, 32), np.nan, np.float32)}), "NaN"),
        ("typo key", pack(**{"assistron/guidance/qdd": np.ones(7)}), "unknown request key"),
        ("object dtype", pack(**{img: _raw_ndarray("|O", [1], b"\0" * 8)}), "dtype"),
        ("short buffer", pack(**{img: _raw_ndarray("|u1", [224, 224, 3], b"\0")}), "bytes"),
    ]


_DROP = object()


def test_every_malformed_request_is_refused_by_name_and_the_server_keeps_serving(
    server, policy, obs, helpers
):
    bystander = openpi(server)  # connected all along: it must not notice the refusals
    for case, frame, words in _bad_messages(obs, helpers):
        with wsc.connect(server.url, compression=None, max_size=None) as ws:
            ws.recv(timeout=5)  # metadata
            ws.send(frame)
            error = ws.recv(timeout=5)
            assert isinstance(error, str) and error.startswith("bad request"), case
            assert words in error, (case, error)
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=5)
            assert closed.value.rcvd.code == 1008, case
    expected = helpers.local_plan(policy, obs, 5)
    for client in (bystander, openpi(server)):  # the old connection and a new one
        actions = client.infer(_valid(obs, helpers))["actions"]
        np.testing.assert_array_equal(actions.astype(np.float64), expected)


def test_openpi_client_sees_the_reason_of_a_refusal(server, obs):
    bad = {**obs.droid, "observation/joint_position": np.zeros(3)}
    with pytest.raises(RuntimeError, match=r"observation/joint_position must have shape \(7,\)"):
        openpi(server).infer(bad)


def test_oversized_message_is_cut_off_and_others_still_served(server, obs):
    huge = {**obs.droid, "observation/wrist_image_left": np.zeros((1500, 1500, 3), np.uint8)}
    client = openpi(server)
    with pytest.raises(ConnectionClosed) as closed:
        client.infer(huge)  # 6.4 MB > the 4 MB default: websockets closes with 1009
    assert closed.value.rcvd.code == 1009
    assert "exceeds" in closed.value.rcvd.reason
    assert openpi(server).infer(obs.droid)["actions"].shape == (15, 8)


class FailingPolicy:
    """A policy whose inference raises (a bug or a fault inside the policy)."""

    def __init__(self, layout):
        self.layout = layout

    def plan(self, request: ChunkRequest) -> np.ndarray:
        raise RuntimeError("CUDA out of memory (simulated)")


def test_unexpected_exception_sends_the_traceback_and_closes_1011(policy, obs):
    srv = PolicyServer(FailingPolicy(policy.layout), ServeConfig(port=0), spec="failing")
    with ServerThread(srv) as thread:
        for _ in range(2):  # the server survives its own failure
            with wsc.connect(thread.url, compression=None, max_size=None) as ws:
                ws.recv(timeout=5)
                ws.send(msgpack_numpy.packb(obs.droid))
                text = ws.recv(timeout=5)
                assert "Traceback" in text and "CUDA out of memory (simulated)" in text
                with pytest.raises(ConnectionClosed) as closed:
                    ws.recv(timeout=5)
                assert closed.value.rcvd.code == 1011


def test_serve_command_on_a_busy_port_exits_2_naming_the_fix(server, capsys):
    from assistron.app.cli import main

    code = main(["serve", "--port", str(server.port), "--no-warmup", "--threads", "1"])
    assert code == 2
    err = capsys.readouterr().err
    assert f"cannot listen on 127.0.0.1:{server.port}" in err and "--port" in err
