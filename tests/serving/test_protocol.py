"""The wire format (byte-compatible with openpi_client's msgpack_numpy) and request validation,
fuzzed with hypothesis: the validator raises RequestError and nothing else, and never accepts
an invalid request."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from openpi_client import msgpack_numpy

from assistron.core.interfaces import ActionLayout, Guidance
from assistron.policies.remote import protocol as P

LAYOUT = ActionLayout()
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def valid_message(small: bool = False) -> dict:
    """A valid DROID request with guidance and noise (``small``: 16 px images, for fuzzing)."""
    n = 16 if small else 224
    rng = np.random.default_rng(0)
    return {
        P.EXTERIOR: rng.integers(0, 256, (n, n, 3), dtype=np.uint8),
        P.WRIST: rng.integers(0, 256, (n, n, 3), dtype=np.uint8),
        P.JOINTS: rng.normal(size=7),
        P.GRIPPER: np.array([0.5], np.float32),
        P.PROMPT: "open the drawer",
        P.QD: np.full(7, 0.2),
        P.VARIANCE: np.float64(0.01),
        P.BLENDER: "posterior",
        P.JACOBIAN: "vjp",
        P.NUM_STEPS: 5,
        P.NOISE: rng.normal(size=(15, 32)).astype(np.float32),
    }


def parse(msg: dict, size: int = 224) -> P.ServeRequest:
    return P.parse_request(msgpack_numpy.packb(msg), LAYOUT, image_size=size)


def test_codec_is_byte_compatible_with_openpi_client():
    msg = {**valid_message(), "scalar": np.float32(2.5), "nested": {"x": [np.int64(3)]}}
    ours = P.packb(msg)
    assert ours == msgpack_numpy.packb(msg)  # the same bytes as openpi's packer
    back = msgpack_numpy.unpackb(ours)
    mine = P.unpackb(msgpack_numpy.packb(msg))
    for key in (P.EXTERIOR, P.NOISE, P.JOINTS):
        np.testing.assert_array_equal(mine[key], msg[key])
        np.testing.assert_array_equal(back[key], msg[key])
        assert mine[key].dtype == msg[key].dtype
    assert mine["scalar"] == np.float32(2.5) and type(mine["scalar"]) is np.float32
    assert mine["nested"]["x"][0] == 3


def test_valid_request_maps_droid_keys_and_builds_guidance():
    msg = valid_message()
    req = parse(msg)
    assert set(req.observation) == {
        "exterior_image",
        "wrist_image",
        "joint_position",
        "gripper_position",
    }
    np.testing.assert_array_equal(req.observation["wrist_image"], msg[P.WRIST])
    assert req.observation["gripper_position"].shape == (1,)
    assert req.prompt == "open the drawer" and req.num_steps == 5
    assert isinstance(req.guidance, Guidance)
    assert req.guidance.blender == "posterior" and req.guidance.params == {"jacobian": "vjp"}
    np.testing.assert_array_equal(req.guidance.qd, np.full(7, 0.2))
    np.testing.assert_array_equal(req.noise, msg[P.NOISE])


def test_plain_openpi_request_is_unguided():
    msg = {k: v for k, v in valid_message().items() if not k.startswith("assistron/")}
    req = parse(msg)
    assert req.guidance is None and req.noise is None and req.seed is None
    assert req.num_steps == 10


def test_decoder_never_builds_object_or_structured_arrays():
    for dtype in ("|O", "|V8", "<c8", "[('a', '<f4')]", "|S4", ">f4"):
        obj = {b"__ndarray__": True, b"data": b"\0" * 8, b"dtype": dtype, b"shape": [1]}
        with pytest.raises(P.RequestError, match="dtype"):
            P.unpackb(msgpack.packb({"x": obj}))
    with pytest.raises(TypeError):
        P.packb(np.array([object()]))


def test_encode_helpers_round_trip_through_the_validator():
    guidance = Guidance(
        np.full(7, 0.1), np.full(7, 0.02), gripper=1.0, blender="linear", params={"alpha": 0.3}
    )
    obs = {
        "exterior_image": np.zeros((224, 224, 3), np.uint8),
        "wrist_image": np.zeros((224, 224, 3), np.uint8),
        "joint_position": np.zeros(7),
        "gripper_position": np.zeros(1),
    }
    msg = {**P.encode_observation(obs, "pick the cup"), **P.encode_guidance(guidance)}
    req = P.parse_request(P.packb(msg), LAYOUT)
    assert req.prompt == "pick the cup"
    assert req.guidance.gripper == 1.0 and req.guidance.params == {"alpha": 0.3}
    np.testing.assert_array_equal(req.guidance.variance, np.full(7, 0.02))


# --------------------------------------------------------------------------------- fuzzing
json_like = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.text(max_size=30) | st.binary(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes_are_refused(data):
    with pytest.raises(P.RequestError):
        P.parse_request(data, LAYOUT)


@FUZZ
@given(json_like)
def test_random_msgpack_structures_are_refused(obj):
    with pytest.raises(P.RequestError):
        P.parse_request(msgpack.packb(obj), LAYOUT)


@FUZZ
@given(st.sampled_from([P.EXTERIOR, P.WRIST]), json_like)
def test_random_values_in_place_of_an_image_are_refused(key, value):
    msg = {**valid_message(small=True), key: value}
    with pytest.raises(P.RequestError):
        P.parse_request(msgpack.packb(msg, default=msgpack_numpy.pack_array), LAYOUT, 16)


def _corrupt_array(arr: np.ndarray, data: st.DataObject) -> np.ndarray:
    kind = data.draw(st.sampled_from(["nan", "shape", "dtype"]))
    if kind == "nan" and arr.dtype.kind == "f":
        out = arr.copy().reshape(-1)
        out[data.draw(st.integers(0, out.size - 1))] = data.draw(
            st.sampled_from([np.nan, np.inf, -np.inf])
        )
        return out.reshape(arr.shape)
    if kind == "dtype" and arr.dtype == np.uint8:
        return arr.astype(data.draw(st.sampled_from([np.float32, np.int16, np.bool_])))
    extra = data.draw(st.integers(1, 3))
    return np.resize(arr, arr.size + extra)  # one dimension, wrong length


@FUZZ
@given(st.data())
def test_one_corrupted_field_is_refused(data):
    msg = valid_message(small=True)
    key = data.draw(st.sampled_from(list(msg)))
    value = msg[key]
    if isinstance(value, np.ndarray) and value.ndim > 0:
        msg[key] = _corrupt_array(value, data)
    elif data.draw(st.booleans()):
        del msg[key]
        if key in (P.BLENDER, P.JACOBIAN, P.NUM_STEPS, P.NOISE, P.VARIANCE):
            return  # optional keys: their defaults make a valid request
    else:
        msg[key] = data.draw(st.sampled_from([[], {}, "", b"x", True, np.nan]))  # never valid
    with pytest.raises(P.RequestError):
        P.parse_request(msgpack_numpy.packb(msg), LAYOUT, 16)


def test_the_unfuzzed_small_message_is_valid():
    """The fuzz tests corrupt this message, so it must itself be accepted."""
    assert P.parse_request(msgpack_numpy.packb(valid_message(small=True)), LAYOUT, 16)
