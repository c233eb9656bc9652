"""Fuzzing checkpoint loading: the embedded policy (``load_checkpoint`` / ``EmbeddedPolicy.load``)
and the interaction detector (``InteractionDetector.load``, ``load_net_state``,
``load_imagenet_weights``).

Two kinds of input: byte-level mutations of a real file (bit flips, overwritten, inserted and
deleted bytes, truncation) and structural mutations of a real checkpoint dict (keys removed,
values replaced by other types, tensors of other shapes/dtypes or holding NaN/Inf) saved with
``torch.save``. Property: loading raises :class:`~assistron.errors.ConfigError` (a ``UserError``
and ``ValueError``) whose message names the file, or returns an object that holds exactly what
the file holds (weights, statistics, config), all finite -- never another exception, and never a
silently different model (a flipped bit in tensor data is caught by the zip CRC32).

Example counts (``ASSISTRON_FUZZ_EXAMPLES`` = N, default 200): N for the in-memory and
random-bytes tests, N/3 for the policy-file and ``load_net_state`` tests (each loads a model),
N/8 for the ~23 MB detector and ImageNet-weights files (a ResNet-18 in fp16), to keep the folder
under a minute on two busy cores.
"""

from __future__ import annotations

import copy
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from assistron.detector.model import (
    DetectorConfig,
    InteractionDetector,
    InteractionNet,
    load_imagenet_weights,
    load_net_state,
)
from assistron.errors import ConfigError, UserError
from assistron.policies.embedded import EmbeddedPolicy, EmbeddedProcessor, tiny_config
from assistron.policies.embedded.config import EmbeddedPolicyConfig
from assistron.policies.embedded.processor import QuantileStats

pytestmark = pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")

TRIED: Counter[str] = Counter()
"""Inputs tried per property (read by ``benchmarks/fuzz.py``)."""

PROFILE = settings.get_profile("assistron-fuzz")
FUZZ = settings(PROFILE)
FUZZ_MEDIUM = settings(PROFILE, max_examples=max(10, PROFILE.max_examples // 3))
FUZZ_HEAVY = settings(PROFILE, max_examples=max(10, PROFILE.max_examples // 8))


# ------------------------------------------------------------------ the files under test


class Reference(tuple):
    """(file bytes, the dict it holds), with a short repr for hypothesis' failure reports."""

    def __repr__(self) -> str:
        return f"<reference file of {len(self[0])} bytes>"


class ShortDict(dict):
    def __repr__(self) -> str:
        return f"<state_dict of {len(self)} tensors>"


def tiny_policy(seed: int = 0) -> EmbeddedPolicy:
    """A tiny policy with random weights and non-trivial statistics (no text encoder needed)."""
    torch.manual_seed(seed)
    cfg = tiny_config()
    e = cfg.layout.executed_dims
    stats = QuantileStats(
        -torch.linspace(0.5, 2.0, e), torch.linspace(0.3, 1.5, e), torch.zeros(e), torch.ones(e)
    )
    proc = EmbeddedProcessor(cfg, stats, QuantileStats.identity(cfg.state_dim), (48, 48))
    policy = EmbeddedPolicy(cfg, proc)
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    policy.metadata = {"tasks": ["open the drawer"]}
    return policy


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> tuple[bytes, dict[str, Any]]:
    path = tiny_policy().save(tmp_path_factory.mktemp("ckpt") / "p.pt")
    return Reference((path.read_bytes(), torch.load(path, weights_only=True)))


@pytest.fixture(scope="module")
def detector_file(tmp_path_factory) -> tuple[bytes, dict[str, Any]]:
    torch.manual_seed(0)
    det = InteractionDetector(DetectorConfig(image_size=32, variant="unified"))
    path = det.save(tmp_path_factory.mktemp("det") / "d.pt")
    return Reference((path.read_bytes(), torch.load(path, weights_only=True)))


@pytest.fixture(scope="module")
def target_net() -> InteractionNet:
    """One net to load into (building a ResNet-18 per example would dominate the run time)."""
    return InteractionNet(32)


@pytest.fixture(scope="module")
def imagenet_file(tmp_path_factory) -> tuple[bytes, dict[str, Any]]:
    from torchvision.models import resnet18

    torch.manual_seed(0)
    state = {
        k: v.half() if v.is_floating_point() else v for k, v in resnet18().state_dict().items()
    }
    path = tmp_path_factory.mktemp("inet") / "resnet18.pth"
    torch.save(state, path)
    return Reference((path.read_bytes(), state))


# ------------------------------------------------------------------ mutation strategies


@st.composite
def byte_mutation(draw: st.DrawFn, size: int) -> list[tuple]:
    """Up to 4 edits of a file of ``size`` bytes, applied in order by :func:`apply_bytes`."""
    ops = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "set", "zero", "insert", "delete", "truncate"]))
        # positions near the start (headers, the pickle), the end (zip directory) or anywhere
        pos = draw(
            st.integers(0, min(size - 1, 600))
            | st.integers(max(0, size - 600), size - 1)
            | st.integers(0, size - 1)
        )
        if kind == "flip":
            ops.append((kind, pos, draw(st.integers(0, 7))))
        elif kind == "set":
            ops.append((kind, pos, draw(st.integers(0, 255))))
        elif kind in ("zero", "delete"):
            ops.append((kind, pos, draw(st.integers(1, 64))))
        elif kind == "insert":
            ops.append((kind, pos, draw(st.binary(min_size=1, max_size=16))))
        else:
            ops.append((kind, pos, None))
    return ops


def apply_bytes(data: bytes, ops: list[tuple]) -> bytes:
    b = bytearray(data)
    for kind, pos, arg in ops:
        pos = min(pos, max(0, len(b) - 1))
        if kind == "flip" and b:
            b[pos] ^= 1 << arg
        elif kind == "set" and b:
            b[pos] = arg
        elif kind == "zero":
            b[pos : pos + arg] = bytes(len(b[pos : pos + arg]))
        elif kind == "insert":
            b[pos:pos] = arg
        elif kind == "delete":
            del b[pos : pos + arg]
        elif kind == "truncate":
            del b[pos:]
    return bytes(b)


WEIRD = st.sampled_from(
    [
        None,
        0,
        -1,
        1,
        2**40,
        2**70,
        1.5,
        math.nan,
        math.inf,
        "x",
        "",
        [],
        {},
        [1, 2],
        (3,),
        True,
        {"a": 1},
        b"\x00",
    ]
).map(copy.deepcopy) | st.builds(
    lambda shape, dtype, fill: torch.full(shape, fill).to(dtype),
    st.lists(st.integers(0, 3), max_size=3).map(tuple),
    st.sampled_from([torch.float32, torch.float16, torch.int64, torch.bool, torch.complex64]),
    st.sampled_from([0.0, 1.0, math.nan, math.inf, -math.inf]),
)


def paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path into nested dicts/lists (tensors are leaves)."""
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += paths(v, (*prefix, i))
    return out


def get(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def copy_containers(obj: Any) -> Any:
    """A copy of the nested dicts/lists of ``obj``; tensors and scalars are shared (the
    mutations below replace tensors, never edit them in place)."""
    if isinstance(obj, dict):
        return {k: copy_containers(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [copy_containers(v) for v in obj]
    return obj


@st.composite
def structural_mutation(draw: st.DrawFn, base: dict[str, Any]) -> dict[str, Any]:
    """``base`` (copied) with 1-3 edits: delete, replace, poison or reshape a value."""
    obj = copy_containers(base)
    for _ in range(draw(st.integers(1, 3))):
        ps = paths(obj)
        if not ps:
            break
        path = draw(st.sampled_from(ps))
        parent, key = get(obj, path[:-1]), path[-1]
        value = parent[key]
        kinds = ["delete", "replace"]
        if isinstance(value, torch.Tensor) and value.numel():
            kinds += ["poison", "reshape", "dtype", "scale"]
        kind = draw(st.sampled_from(kinds))
        if kind == "delete":
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
        elif kind == "replace":
            parent[key] = draw(WEIRD)
        elif kind == "poison":  # one element NaN/Inf
            t = value.clone().float()
            t.view(-1)[draw(st.integers(0, t.numel() - 1))] = draw(
                st.sampled_from([math.nan, math.inf, -math.inf])
            )
            parent[key] = t.to(value.dtype) if value.is_floating_point() else t
        elif kind == "reshape":
            parent[key] = value.reshape(-1)[: draw(st.integers(0, value.numel() - 1))].clone()
        elif kind == "dtype":
            parent[key] = value.to(draw(st.sampled_from([torch.int64, torch.bool, torch.float64])))
        else:  # a valid but different value: must load and be what the file says
            parent[key] = value * 2
    return obj


def expect_config_error(path: Path, fn: Callable[[], Any]) -> Any | None:
    """``fn()``; a ConfigError must name ``path``. Returns the result or None."""
    try:
        return fn()
    except ConfigError as exc:
        assert isinstance(exc, UserError) and isinstance(exc, ValueError)
        assert str(path) in str(exc), str(exc)
        return None


def assert_tensors_equal(got: dict[str, torch.Tensor], want: dict[str, Any]) -> None:
    assert set(got) == set(want)
    for k, v in got.items():
        assert isinstance(want[k], torch.Tensor)
        w = want[k].to(v.dtype)
        assert torch.isfinite(v).all() if v.is_floating_point() else True, k
        assert torch.equal(v, w), k


# ------------------------------------------------------------------ the embedded policy


def check_policy(path: Path, file_dict: dict[str, Any] | None) -> None:
    """Load ``path``; if it loads, it must be exactly ``file_dict`` (the dict it holds)."""
    policy = expect_config_error(path, lambda: EmbeddedPolicy.load(path))
    if policy is None:
        return
    assert file_dict is not None, "a mutated file loaded although its bytes changed"
    assert policy.config == EmbeddedPolicyConfig.from_dict(file_dict["config"])
    assert_tensors_equal(policy.model.state_dict(), file_dict["model"])
    proc = file_dict["processor"]
    for name in ("action_stats", "state_stats"):
        got = getattr(policy.processor, name).to_dict()
        assert_tensors_equal(got, proc[name])
        assert (got["q99"] >= got["q01"]).all()
    assert policy.metadata == dict(file_dict.get("metadata") or {})


@FUZZ_MEDIUM
@given(data=st.data())
def test_policy_byte_mutations(tmp_path_factory, policy_file, data) -> None:
    TRIED["policy_bytes"] += 1
    raw, ckpt = policy_file
    mutated = apply_bytes(raw, data.draw(byte_mutation(len(raw))))
    path = tmp_path_factory.mktemp("p") / "m.pt"
    path.write_bytes(mutated)
    # bytes that still load must hold the original checkpoint (e.g. an edit in zip padding)
    check_policy(path, ckpt)


@FUZZ_MEDIUM
@given(data=st.data())
def test_policy_structural_mutations(tmp_path_factory, policy_file, data) -> None:
    TRIED["policy_structure"] += 1
    _, ckpt = policy_file
    mutated = data.draw(structural_mutation(ckpt))
    path = tmp_path_factory.mktemp("p") / "s.pt"
    torch.save(mutated, path)
    check_policy(path, mutated)


@FUZZ
@given(raw=st.binary(max_size=2000))
def test_policy_random_bytes(tmp_path_factory, raw) -> None:
    TRIED["policy_random_bytes"] += 1
    path = tmp_path_factory.mktemp("p") / "r.pt"
    path.write_bytes(raw)
    assert expect_config_error(path, lambda: EmbeddedPolicy.load(path)) is None


def test_policy_findings(tmp_path: Path, policy_file) -> None:
    """Findings of this fuzzing, each a clear ConfigError now (they were silent or a crash)."""
    raw, ckpt = policy_file
    cases = {
        "nan_weight": lambda c: c["model"]["action_out.bias"].__setitem__(0, math.nan),
        "swapped_stats": lambda c: c["processor"]["action_stats"].update(
            q01=c["processor"]["action_stats"]["q99"], q99=c["processor"]["action_stats"]["q01"]
        ),
        "layout_not_a_dict": lambda c: c.__setitem__("action_layout", [15, 32, 8]),
        "config_layout_differs": lambda c: c["config"]["layout"].__setitem__("fps", 10.0),
        "huge_depth": lambda c: c["config"].__setitem__("depth", 10**9),
        "nan_period": lambda c: c["config"].__setitem__("min_period", math.nan),
        "other_text_encoder": lambda c: c.__setitem__("text_encoder", "bert-base-uncased"),
        # a 0-d complex tensor for a layout number: it compared with NotImplementedError
        "complex_fps": lambda c: c["config"]["layout"].__setitem__(
            "fps", torch.full((), 1.0).to(torch.complex64)
        ),
    }
    for name, edit in cases.items():
        c = copy.deepcopy(ckpt)
        edit(c)
        torch.save(c, tmp_path / f"{name}.pt")
        with pytest.raises(ConfigError, match=str(tmp_path)):
            EmbeddedPolicy.load(tmp_path / f"{name}.pt")
    # one flipped bit in the weights' bytes: torch.load alone returns different weights
    import zipfile

    orig = tmp_path / "orig.pt"
    orig.write_bytes(raw)
    with zipfile.ZipFile(orig) as z:
        info = max(z.infolist(), key=lambda i: i.file_size)  # the largest tensor's storage
    head = info.header_offset  # local header: name and extra lengths at bytes 26..30
    start = head + 30 + int.from_bytes(raw[head + 26 : head + 28], "little")
    start += int.from_bytes(raw[head + 28 : head + 30], "little")
    flipped = bytearray(raw)
    flipped[start + info.file_size // 2] ^= 0x10
    (tmp_path / "flip.pt").write_bytes(bytes(flipped))
    silently = torch.load(tmp_path / "flip.pt", weights_only=True)["model"]
    assert any(not torch.equal(silently[k], v) for k, v in ckpt["model"].items())
    with pytest.raises(ConfigError, match="CRC32 mismatch"):
        EmbeddedPolicy.load(tmp_path / "flip.pt")


# ------------------------------------------------------------------ the detector


def check_detector(path: Path, blob: dict[str, Any] | None) -> None:
    det = expect_config_error(path, lambda: InteractionDetector.load(path))
    if det is None:
        return
    assert blob is not None
    cfg = blob["config"]
    assert det.config.variant == cfg.get("variant", "dual")
    assert det.config.image_size == cfg.get("image_size", 96)
    assert all(math.isfinite(x) for x in (*det.config.mean, *det.config.std))
    assert all(s > 0 for s in det.config.std)
    for n, net in det.nets.items():
        state = {k.removeprefix("backbone."): v for k, v in blob["nets"][n].items()}
        assert_tensors_equal(net.backbone.state_dict(), state)


@FUZZ_HEAVY
@given(data=st.data())
def test_detector_byte_mutations(tmp_path_factory, detector_file, data) -> None:
    TRIED["detector_bytes"] += 1
    raw, blob = detector_file
    path = tmp_path_factory.mktemp("d") / "m.pt"
    path.write_bytes(apply_bytes(raw, data.draw(byte_mutation(len(raw)))))
    check_detector(path, blob)


@FUZZ_HEAVY
@given(data=st.data())
def test_detector_structural_mutations(tmp_path_factory, detector_file, data) -> None:
    TRIED["detector_structure"] += 1
    _, blob = detector_file
    # mutate the config and the file's top level; nets[...] are fuzzed by load_net_state below
    small = {**blob, "nets": {"unified": {}}}
    mutated = data.draw(structural_mutation(small))
    if isinstance(mutated.get("nets"), dict) and mutated["nets"].get("unified") == {}:
        mutated["nets"]["unified"] = blob["nets"]["unified"]
    path = tmp_path_factory.mktemp("d") / "s.pt"
    torch.save(mutated, path)
    check_detector(path, mutated)


@pytest.fixture(scope="module")
def net_state(detector_file) -> dict[str, torch.Tensor]:
    return ShortDict(detector_file[1]["nets"]["unified"])


@FUZZ_MEDIUM
@given(data=st.data())
def test_load_net_state_mutations(net_state, target_net, data) -> None:
    TRIED["net_state"] += 1
    mutated = data.draw(structural_mutation(net_state))
    try:
        load_net_state(target_net, mutated, "fuzzed")
    except ConfigError as exc:
        assert "fuzzed" in str(exc)
        return
    assert_tensors_equal(target_net.backbone.state_dict(), mutated)


@FUZZ_HEAVY
@given(data=st.data())
def test_imagenet_weights_byte_mutations(tmp_path_factory, imagenet_file, target_net, data) -> None:
    TRIED["imagenet_bytes"] += 1
    raw, state = imagenet_file
    path = tmp_path_factory.mktemp("i") / "resnet18.pth"
    path.write_bytes(apply_bytes(raw, data.draw(byte_mutation(len(raw)))))
    net = expect_config_error(path, lambda: load_imagenet_weights(target_net, path))
    if net is not None:
        body = {k: v for k, v in state.items() if not k.startswith("fc.")}
        got = {k: v for k, v in net.backbone.state_dict().items() if not k.startswith("fc.")}
        assert_tensors_equal(got, body)


@FUZZ
@given(raw=st.binary(max_size=2000))
def test_detector_random_bytes(tmp_path_factory, target_net, raw) -> None:
    TRIED["detector_random_bytes"] += 1
    path = tmp_path_factory.mktemp("d") / "r.pt"
    path.write_bytes(raw)
    assert expect_config_error(path, lambda: InteractionDetector.load(path)) is None
    assert expect_config_error(path, lambda: load_imagenet_weights(target_net, path)) is None
