"""``ws://`` to a plain openpi server (openpi's own ``serve_policy`` with pi05_droid) and to an
Assistron server whose model speaks DROID's units.

The plain server here is openpi's ``WebsocketPolicyServer`` protocol written with openpi's own
codec (``openpi_client.msgpack_numpy``) and websockets: empty metadata (pi05_droid's
``policy_metadata``), one msgpack observation per frame, ``{"actions", "server_timing"}`` back.
In place of the model, it reads the request the way openpi's ``DroidInputs``
(``src/openpi/policies/droid_policy.py``) does and answers a fixed chunk in DROID's units."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch
from openpi_client import msgpack_numpy
from websockets.sync.server import serve as sync_serve

from assistron.core.action_space import DROID_RAD_PER_S
from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.errors import ConfigError
from assistron.policies.registry import make_policy
from assistron.policies.remote.client import RemotePolicy, RemoteRequestError
from assistron.serving.server import PolicyServer, ServeConfig, ServerThread

PROMPT = "open the drawer"
DROID_KEYS = {
    "observation/exterior_image_1_left",
    "observation/wrist_image_left",
    "observation/joint_position",
    "observation/gripper_position",
    "prompt",
}
"""What openpi's DroidInputs reads (and examples/droid/main.py sends)."""

# DROID units: joint velocities in [-1, 1] (1.0 = 3 rad/s), one step over 1 (max-norm), gripper
CHUNK = np.zeros((15, 8), np.float32)
CHUNK[:, 0] = 1.0
CHUNK[:, 1] = np.linspace(-0.5, 0.5, 15)
CHUNK[3, :7] = [2.0, 0.5, 0, 0, 0, 0, -1.0]
CHUNK[:, 7] = np.linspace(0.0, 1.0, 15)


def droid_inputs(obs: dict) -> dict:
    """openpi's DroidInputs(model_type=PI05) on the request: what the model would be fed."""
    gripper = np.asarray(obs["observation/gripper_position"])
    if gripper.ndim == 0:
        gripper = gripper[np.newaxis]
    state = np.concatenate([obs["observation/joint_position"], gripper])
    base, wrist = (
        np.asarray(obs[k])
        for k in ("observation/exterior_image_1_left", "observation/wrist_image_left")
    )
    return {
        "state": state,
        "image": {
            "base_0_rgb": base,
            "left_wrist_0_rgb": wrist,
            "right_wrist_0_rgb": np.zeros_like(base),
        },
        "prompt": obs["prompt"],
    }


class PlainOpenpiServer:
    """openpi's websocket protocol with its own codec; records what it was sent."""

    def __init__(self) -> None:
        self.received: list[dict] = []
        self._server = sync_serve(self._handler, "127.0.0.1", 0, compression=None)
        threading.Thread(target=self._server.serve_forever, daemon=True).start()
        self.port = self._server.socket.getsockname()[1]

    def _handler(self, ws) -> None:
        packer = msgpack_numpy.Packer()
        ws.send(packer.pack({}))  # pi05_droid's policy metadata: nothing about units
        for message in ws:
            obs = msgpack_numpy.unpackb(message)
            self.received.append(obs)
            droid_inputs(obs)  # raises as openpi would on a malformed request
            ws.send(packer.pack({"actions": CHUNK, "server_timing": {"infer_ms": 1.0}}))

    def url(self, query: str = "") -> str:
        return f"ws://127.0.0.1:{self.port}{query}"

    def close(self) -> None:
        self._server.shutdown()


@pytest.fixture(scope="module")
def plain():
    server = PlainOpenpiServer()
    yield server
    server.close()


def observation(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "exterior_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "joint_position": rng.normal(0.0, 0.5, 7),
        "gripper_position": np.array([0.4]),
    }


def request(guidance=None, seed: int = 0) -> ChunkRequest:
    return ChunkRequest(observation(seed), PROMPT, guidance)


def test_without_its_action_space_a_plain_openpi_server_is_refused_naming_the_fix(plain):
    remote = RemotePolicy(plain.url(), timeout_s=5)
    with pytest.raises(ConfigError, match=r"\?action_space=droid"):
        remote.plan(request())
    with pytest.raises(ConfigError, match="plain openpi server"):
        make_policy(plain.url()).layout  # noqa: B018  (at start-up, before any tick)
    remote.close()


@pytest.mark.parametrize("speed", [None, 0.5])
def test_action_space_droid_converts_its_chunks_to_rad_per_s(plain, speed):
    query = "?action_space=droid" + ("" if speed is None else f"&speed={speed}")
    remote = make_policy(plain.url(query), timeout_s=5)
    assert (remote.layout.action_space, remote.layout.speed) == ("droid", speed or 1.0)
    got = remote.plan(request())
    gain = DROID_RAD_PER_S * (speed or 1.0)
    np.testing.assert_allclose(got[:, 0][np.arange(15) != 3], gain)  # 1.0 = 3 rad/s x speed
    np.testing.assert_allclose(
        got[:, 1][np.arange(15) != 3], CHUNK[:, 1][np.arange(15) != 3] * gain, rtol=1e-6
    )
    np.testing.assert_allclose(got[3, :7], np.array([1, 0.25, 0, 0, 0, 0, -0.5]) * gain)  # max-norm
    np.testing.assert_array_equal(got[:, 7], (CHUNK[:, 7] > 0.5).astype(float))  # binarized
    with pytest.raises(RemoteRequestError, match="cannot apply the user's command"):
        remote.plan(request(Guidance(np.ones(7))))  # AUTO only, by design
    remote.close()


def test_joint_velocity_takes_the_chunks_as_rad_per_s(plain):
    remote = make_policy(plain.url("?action_space=joint_velocity"), timeout_s=5)
    np.testing.assert_array_equal(remote.plan(request()), CHUNK.astype(np.float64))
    remote.close()


def test_the_request_has_what_openpis_droid_policy_reads(plain):
    remote = make_policy(plain.url("?action_space=droid"), timeout_s=5)
    obs = observation(3)
    remote.plan(ChunkRequest(obs, PROMPT))
    sent = plain.received[-1]
    assert set(sent) == DROID_KEYS  # nothing else: a plain server gets no assistron/ keys
    for key in ("observation/exterior_image_1_left", "observation/wrist_image_left"):
        assert sent[key].shape == (224, 224, 3) and sent[key].dtype == np.uint8
    np.testing.assert_array_equal(sent["observation/exterior_image_1_left"], obs["exterior_image"])
    assert sent["observation/joint_position"].shape == (7,)
    assert sent["observation/gripper_position"].shape == (1,)
    assert sent["prompt"] == PROMPT
    fed = droid_inputs(sent)
    np.testing.assert_array_equal(fed["state"], np.concatenate([obs["joint_position"], [0.4]]))
    remote.close()


# ------------------------------------------------------------------ an Assistron server
@pytest.fixture(scope="module")
def droid_policy(tmp_path_factory):
    """The tiny pi0.5 imported from openpi's layout (as in
    tests/policies/lerobot/test_openpi_import.py)."""
    from assistron.policies.lerobot.openpi import import_openpi
    from assistron.testing.lerobot import (
        save_pi05_tokenizer,
        tiny_pi05_architecture,
        write_openpi_checkpoint,
    )

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("droid")
    src = write_openpi_checkpoint(root / "src")
    with tiny_pi05_architecture():
        import_openpi(src, root / "out", tokenizer=str(save_pi05_tokenizer(root / "tok")))
        return make_policy(f"lerobot:{root / 'out'}", device="cpu")


def test_an_assistron_servers_chunks_are_robot_units_and_are_not_converted_twice(droid_policy):
    server = PolicyServer(droid_policy, ServeConfig(port=0), spec="imported pi05_droid")
    with ServerThread(server) as st:
        assert server.metadata()["layout"]["action_space"] == "droid"
        remote = RemotePolicy(st.url, timeout_s=30)
        agreeing = RemotePolicy(f"{st.url}?action_space=droid", timeout_s=30)
        for g in (None, Guidance(np.array([0.9, -0.6, 0.3, 0.0, 1.2, -0.3, 0.6]), 0.01)):

            def req(g=g):
                return ChunkRequest(
                    observation(), PROMPT, g, 5, generator=torch.Generator().manual_seed(2)
                )

            local = droid_policy.plan(req())
            np.testing.assert_allclose(remote.plan(req()), local, rtol=0, atol=1e-6)
            np.testing.assert_allclose(agreeing.plan(req()), local, rtol=0, atol=1e-6)
        assert remote.layout == droid_policy.layout
        with pytest.raises(ConfigError, match="drop \\?action_space=joint_velocity"):
            RemotePolicy(f"{st.url}?action_space=joint_velocity", timeout_s=30).layout  # noqa: B018
        remote.close()
        agreeing.close()
