"""openpi's websocket wire format, and the validation of one ``assistron serve`` request.

The codec is openpi's ``msgpack_numpy`` exactly (``openpi_client/msgpack_numpy.py``): a numpy
array travels as ``{b"__ndarray__": True, b"data": bytes, b"dtype": str, b"shape": list}``, a
numpy scalar as ``{b"__npgeneric__": True, b"data": item, b"dtype": str}``. It is written here
with ``msgpack`` alone (``openpi_client`` is a test-only dependency) and, unlike openpi's, the
decoder accepts only plain numeric dtypes (no object, void or structured arrays, never pickle)
and checks that the buffer matches the shape.

:func:`parse_request` turns one message into a :class:`ServeRequest` or raises
:class:`RequestError`, whose message names the offending key and the fix. It never raises
anything else, whatever the bytes are (``tests/serving/test_protocol.py`` fuzzes it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from assistron.core.interfaces import ARM_DOF, SIGMA_U_VAR, ActionLayout, Guidance

PROTOCOL_VERSION = 1
"""Bumped when a request or reply key changes meaning."""

EXTERIOR = "observation/exterior_image_1_left"
WRIST = "observation/wrist_image_left"
JOINTS = "observation/joint_position"
GRIPPER = "observation/gripper_position"
PROMPT = "prompt"
DROID_TO_ASSISTRON = {
    EXTERIOR: "exterior_image",
    WRIST: "wrist_image",
    JOINTS: "joint_position",
    GRIPPER: "gripper_position",
}
"""openpi's DROID observation keys -> Assistron's observation keys."""

PREFIX = "assistron/"
QD = "assistron/guidance/qd"
VARIANCE = "assistron/guidance/variance"
GRIPPER_CMD = "assistron/guidance/gripper"
GRIPPER_VARIANCE = "assistron/guidance/gripper_variance"
BLENDER = "assistron/guidance/blender"
JACOBIAN = "assistron/guidance/jacobian"
PARAMS = "assistron/guidance/params"
START = "assistron/guidance/start"
NUM_STEPS = "assistron/num_steps"
NOISE = "assistron/noise"
SEED = "assistron/seed"
CHUNK_PREFIX = "assistron/rtc/prefix"
DELAY = "assistron/rtc/inference_delay"
EXECUTION_HORIZON = "assistron/rtc/execution_horizon"
GUIDANCE_KEYS = (QD, VARIANCE, GRIPPER_CMD, GRIPPER_VARIANCE, BLENDER, JACOBIAN, PARAMS, START)
RTC_KEYS = (CHUNK_PREFIX, DELAY, EXECUTION_HORIZON)
ASSISTRON_KEYS = (*GUIDANCE_KEYS, NUM_STEPS, NOISE, SEED, *RTC_KEYS)

MAX_NUM_STEPS = 100
MAX_PROMPT_CHARS = 1000
MAX_PARAMS = 16
MAX_NDIM = 8
MAX_CONTAINER = 4096
"""Most entries of one msgpack list or map (arrays travel as bytes, so requests need few)."""
_DTYPES = {
    np.dtype(t).str: np.dtype(t)
    for t in ("?", "u1", "i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f2", "<f4", "<f8")
}
"""The only dtypes the decoder builds (little-endian plain numbers, as openpi's clients send)."""


class RequestError(ValueError):
    """A malformed request: the message names the problem and how to fix it."""


# ------------------------------------------------------------------------------------ codec
def _pack_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic):
        if obj.dtype.kind in "VOcSUMm":
            raise TypeError(f"cannot send a numpy array of dtype {obj.dtype}")
        if isinstance(obj, np.ndarray):
            return {
                b"__ndarray__": True,
                b"data": obj.tobytes(),
                b"dtype": obj.dtype.str,
                b"shape": obj.shape,
            }
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot send an object of type {type(obj).__name__}")


def packb(obj: Any) -> bytes:
    """msgpack bytes of ``obj`` (dicts, lists, str, numbers, numpy arrays and scalars)."""
    return msgpack.packb(obj, default=_pack_default)


def _dtype(value: Any) -> np.dtype:
    if not isinstance(value, str) or value not in _DTYPES:
        raise RequestError(
            f"unsupported array dtype {value!r}; send little-endian bool, int, uint or float "
            "arrays (numpy dtype.str such as '<f4' or '|u1')"
        )
    return _DTYPES[value]


def _ndarray(obj: Mapping[bytes, Any]) -> np.ndarray:
    dtype = _dtype(obj.get(b"dtype"))
    data, shape = obj.get(b"data"), obj.get(b"shape")
    if not isinstance(data, bytes):
        raise RequestError("an encoded array's b'data' must be bytes")
    if not isinstance(shape, list | tuple) or len(shape) > MAX_NDIM:
        raise RequestError(f"an encoded array's b'shape' must be a list of <= {MAX_NDIM} ints")
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise RequestError(f"an encoded array's shape must be non-negative ints; got {shape!r}")
    if math.prod(shape) * dtype.itemsize != len(data):
        raise RequestError(
            f"an encoded array of shape {tuple(shape)} and dtype {dtype.str} needs "
            f"{math.prod(shape) * dtype.itemsize} bytes of data; got {len(data)}"
        )
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _npgeneric(obj: Mapping[bytes, Any]) -> np.generic:
    dtype = _dtype(obj.get(b"dtype"))
    data = obj.get(b"data")
    if not isinstance(data, bool | int | float):
        raise RequestError("an encoded numpy scalar's b'data' must be a number")
    try:
        return dtype.type(data)
    except (OverflowError, ValueError, TypeError) as exc:
        raise RequestError(f"numpy scalar {data!r} does not fit dtype {dtype.str}") from exc


def _object_hook(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return _ndarray(obj)
    if b"__npgeneric__" in obj:
        return _npgeneric(obj)
    return obj


def unpackb(data: bytes) -> Any:
    """Decode one msgpack message; anything malformed raises :class:`RequestError`."""
    try:
        return msgpack.unpackb(
            data,
            object_hook=_object_hook,
            raw=False,
            strict_map_key=False,
            max_array_len=MAX_CONTAINER,
            max_map_len=MAX_CONTAINER,
        )
    except RequestError:
        raise
    except Exception as exc:  # msgpack raises many kinds (ExtraData, FormatError, ValueError...)
        raise RequestError(
            f"the message is not valid msgpack ({type(exc).__name__}: {exc}); send one "
            "msgpack-encoded dict per binary frame, as openpi_client does"
        ) from exc


# ------------------------------------------------------------------------------ the request
@dataclass(frozen=True, eq=False)
class ServeRequest:
    """A validated request: Assistron observation keys, prompt, guidance and sampling."""

    observation: dict[str, np.ndarray]
    prompt: str
    guidance: Guidance | None = None
    num_steps: int = 10
    noise: np.ndarray | None = None
    seed: int | None = None
    prefix: np.ndarray | None = None
    inference_delay: int = 0
    execution_horizon: int | None = None


def parse_request(message: Any, layout: ActionLayout, image_size: int = 224) -> ServeRequest:
    """Validate one websocket message against the served policy's ``layout``."""
    if not isinstance(message, bytes | bytearray | memoryview):
        raise RequestError(
            "expected a binary frame holding a msgpack-encoded observation dict; got a text "
            "frame (pack the dict with msgpack and send bytes)"
        )
    obj = unpackb(bytes(message))
    if not isinstance(obj, dict):
        raise RequestError(
            f"the request must be a dict of observation keys; got {type(obj).__name__}"
        )
    bad = [k for k in obj if not isinstance(k, str)]
    if bad:
        raise RequestError(f"request keys must be strings; got {bad[0]!r}")
    unknown = sorted(k for k in obj if k.startswith(PREFIX) and k not in ASSISTRON_KEYS)
    if unknown:
        raise RequestError(
            f"unknown request key {unknown[0]!r}; Assistron keys are {', '.join(ASSISTRON_KEYS)}"
        )
    return ServeRequest(
        observation=_observation(obj, image_size),
        prompt=_prompt(obj.get(PROMPT)),
        guidance=_guidance(obj, layout),
        num_steps=_num_steps(obj.get(NUM_STEPS, 10)),
        noise=_noise(obj.get(NOISE), layout),
        seed=_seed(obj),
        **_rtc(obj, layout),
    )


def _rtc(obj: Mapping[str, Any], layout: ActionLayout) -> dict[str, Any]:
    """Real-time chunking's keys: the executing chunk's rest (robot units), the delay in steps
    and the soft horizon (asynchronous execution; ``docs/serving.md``)."""
    given = [k for k in RTC_KEYS if k in obj]
    if CHUNK_PREFIX not in obj:
        if given:
            raise RequestError(f"{given[0]} given without {CHUNK_PREFIX} (the executing chunk)")
        return {}
    prefix = _numeric(obj[CHUNK_PREFIX], CHUNK_PREFIX)
    if (
        prefix.ndim != 2
        or not 1 <= len(prefix) <= layout.horizon
        or prefix.shape[1] != layout.executed_dims
    ):
        raise RequestError(
            f"{CHUNK_PREFIX} must be (k <= {layout.horizon}, {layout.executed_dims}) executed "
            f"actions; got {prefix.shape}"
        )
    if not np.all(np.isfinite(prefix)):
        raise RequestError(f"{CHUNK_PREFIX} holds NaN or Inf; send finite actions")
    delay = _steps(obj.get(DELAY, 0), DELAY, layout.horizon)
    horizon = obj.get(EXECUTION_HORIZON)
    return {
        "prefix": prefix,
        "inference_delay": delay,
        "execution_horizon": None
        if horizon is None
        else _steps(horizon, EXECUTION_HORIZON, layout.horizon),
    }


def _steps(value: Any, key: str, horizon: int) -> int:
    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or not 0 <= value <= horizon:
        raise RequestError(f"{key} must be an integer from 0 to {horizon} (steps); got {value!r}")
    return int(value)


def _observation(obj: Mapping[str, Any], size: int) -> dict[str, np.ndarray]:
    missing = [k for k in DROID_TO_ASSISTRON if k not in obj]
    if missing:
        raise RequestError(
            f"request lacks {', '.join(missing)}; an openpi DROID observation has "
            f"{', '.join(DROID_TO_ASSISTRON)} and prompt"
        )
    return {
        "exterior_image": _image(obj[EXTERIOR], EXTERIOR, size),
        "wrist_image": _image(obj[WRIST], WRIST, size),
        "joint_position": _floats(obj[JOINTS], JOINTS, [(ARM_DOF,)]),
        "gripper_position": _floats(obj[GRIPPER], GRIPPER, [(1,), ()]).reshape(1),
    }


def _image(value: Any, key: str, size: int) -> np.ndarray:
    want = (size, size, 3)
    if not isinstance(value, np.ndarray) or value.dtype != np.uint8 or value.shape != want:
        got = (
            f"shape {value.shape} dtype {value.dtype}"
            if isinstance(value, np.ndarray)
            else type(value).__name__
        )
        raise RequestError(
            f"{key} must be a {want} uint8 image; got {got} (resize with "
            f"openpi_client.image_tools.resize_with_pad(image, {size}, {size}))"
        )
    return value.copy()  # writable, and no longer a view of the message


def _floats(value: Any, key: str, shapes: list[tuple[int, ...]]) -> np.ndarray:
    """A finite float64 array of one of ``shapes`` from a numpy array, scalar or number list."""
    arr = _numeric(value, key)
    if arr.shape not in shapes:
        want = " or ".join(str(s) for s in shapes)
        raise RequestError(f"{key} must have shape {want}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise RequestError(f"{key} holds NaN or Inf; send finite values")
    return arr


def _numeric(value: Any, key: str) -> np.ndarray:
    if isinstance(value, np.ndarray | np.generic) and value.dtype.kind in "fiu":
        return np.array(value, dtype=np.float64)  # a writable copy, not a view of the message
    if isinstance(value, int | float) and not isinstance(value, bool):
        return np.asarray(float(value))
    if isinstance(value, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        return np.asarray(value, dtype=np.float64)
    raise RequestError(f"{key} must be a numeric array or number; got {type(value).__name__}")


def _scalar(value: Any, key: str) -> float:
    return float(_floats(value, key, [(), (1,)]).reshape(()))


def _prompt(value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise RequestError(
            f"{PROMPT!r} must be a non-empty instruction string (e.g. 'open the drawer'); "
            f"got {value!r:.80}"
        )
    if len(value) > MAX_PROMPT_CHARS:
        raise RequestError(f"{PROMPT!r} is {len(value)} characters; keep it <= {MAX_PROMPT_CHARS}")
    return value


def _guidance(obj: Mapping[str, Any], layout: ActionLayout) -> Guidance | None:
    given = [k for k in GUIDANCE_KEYS if k in obj]
    if QD not in obj:
        if given:
            raise RequestError(f"{given[0]} given without {QD} (the user's joint velocity)")
        return None
    qd = _floats(obj[QD], QD, [(ARM_DOF,), (layout.horizon, ARM_DOF)])
    variance = _floats(obj.get(VARIANCE, SIGMA_U_VAR), VARIANCE, [(), (1,), (ARM_DOF,)])
    if not np.all(variance > 0):
        raise RequestError(f"{VARIANCE} must be positive, in (rad/s)^2")
    gripper = obj.get(GRIPPER_CMD)
    blender, params = _blender(obj)
    try:
        return Guidance(
            qd=qd,
            variance=float(variance.reshape(-1)[0]) if variance.size == 1 else variance,
            gripper=None if gripper is None else _scalar(gripper, GRIPPER_CMD),
            gripper_variance=_scalar(obj.get(GRIPPER_VARIANCE, 0.01), GRIPPER_VARIANCE),
            blender=blender,
            params=params,
            start=_steps(obj.get(START, 0), START, layout.horizon),
        )
    except ValueError as exc:
        raise RequestError(f"bad guidance: {exc}") from exc


def _blender(obj: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    from assistron.control.blenders import blender_names, make_blender

    name = obj.get(BLENDER, "posterior")
    if not isinstance(name, str) or name not in blender_names():
        raise RequestError(
            f"unknown {BLENDER} {name!r:.40}; choose from {', '.join(blender_names())}"
        )
    params = obj.get(PARAMS, {})
    if not isinstance(params, dict) or len(params) > MAX_PARAMS:
        raise RequestError(f"{PARAMS} must be a dict of <= {MAX_PARAMS} blender parameters")
    params = dict(params)
    if JACOBIAN in obj:
        params["jacobian"] = obj[JACOBIAN]
    for key, value in params.items():
        if not _is_param(key, value):
            raise RequestError(
                f"blender parameter {key!r:.40} = {value!r:.40} is invalid: parameters are "
                "finite numbers (alpha, gamma, max_weight, prior_std) or jacobian "
                "'identity' | 'vjp'"
            )
    try:
        make_blender(name, params)
    except (ValueError, TypeError) as exc:
        raise RequestError(f"bad {name} blender parameters {params}: {exc}") from exc
    return name, params


def _is_param(key: Any, value: Any) -> bool:
    if key == "jacobian":
        return isinstance(value, str)
    number = isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(key, str) and number and math.isfinite(value)


def _num_steps(value: Any) -> int:
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)
    if not ok or not 1 <= int(value) <= MAX_NUM_STEPS:
        raise RequestError(
            f"{NUM_STEPS} must be an integer from 1 to {MAX_NUM_STEPS} (Euler steps); "
            f"got {value!r:.40}"
        )
    return int(value)


def _noise(value: Any, layout: ActionLayout) -> np.ndarray | None:
    if value is None:
        return None
    want = (layout.horizon, layout.action_dim)
    if not isinstance(value, np.ndarray) or value.dtype.kind != "f" or value.shape != want:
        got = f"{value.dtype} {value.shape}" if isinstance(value, np.ndarray) else value
        raise RequestError(f"{NOISE} must be a float32 array of shape {want}; got {got!r:.60}")
    if not np.all(np.isfinite(value)):
        raise RequestError(f"{NOISE} holds NaN or Inf; send finite initial noise")
    return np.array(value, dtype=np.float32)


def _seed(obj: Mapping[str, Any]) -> int | None:
    value = obj.get(SEED)
    if value is None:
        return None
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)
    if not ok or not 0 <= int(value) < 2**63:
        raise RequestError(f"{SEED} must be an integer in [0, 2**63); got {value!r:.40}")
    if obj.get(NOISE) is not None:
        raise RequestError(f"give {NOISE} or {SEED}, not both")
    return int(value)


# ---------------------------------------------------------------------- client-side helpers
def encode_observation(observation: Mapping[str, Any], prompt: str) -> dict[str, Any]:
    """Assistron observation keys -> openpi's DROID keys (what ``RemotePolicy`` sends)."""
    out: dict[str, Any] = {}
    for droid, key in DROID_TO_ASSISTRON.items():
        if key not in observation:
            raise ValueError(f"observation lacks {key!r}; pass the env observation")
        out[droid] = np.ascontiguousarray(observation[key])
    out[GRIPPER] = out[GRIPPER].reshape(1)
    out[PROMPT] = prompt
    return out


def encode_guidance(guidance: Guidance) -> dict[str, Any]:
    """The request keys that carry ``guidance``."""
    out: dict[str, Any] = {
        QD: np.asarray(guidance.qd, dtype=np.float64),
        VARIANCE: np.asarray(guidance.variance, dtype=np.float64),
        GRIPPER_VARIANCE: float(guidance.gripper_variance),
        BLENDER: guidance.blender,
    }
    if guidance.gripper is not None:
        out[GRIPPER_CMD] = float(guidance.gripper)
    if guidance.params:
        out[PARAMS] = dict(guidance.params)
    if guidance.start:
        out[START] = int(guidance.start)
    return out


def encode_prefix(request: Any) -> dict[str, Any]:
    """The request keys of real-time chunking (none for a fresh chunk)."""
    if request.prefix is None:
        return {}
    out: dict[str, Any] = {
        CHUNK_PREFIX: np.asarray(request.prefix, dtype=np.float64),
        DELAY: int(request.inference_delay),
    }
    if request.execution_horizon is not None:
        out[EXECUTION_HORIZON] = int(request.execution_horizon)
    return out
