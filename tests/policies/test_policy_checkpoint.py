"""Checkpoint round trip and the errors that name their fix."""

from __future__ import annotations

import contextlib
import pickle
import zipfile
from pathlib import Path

import pytest
import torch

from assistron.errors import ConfigError, MissingFileError, UserError
from assistron.policies.embedded import (
    DEFAULT_CHECKPOINT,
    ActionLayout,
    EmbeddedPolicy,
    load_checkpoint,
    tiny_config,
)
from assistron.policies.embedded.config import EmbeddedPolicyConfig
from loop_helpers import UnsafePickle


def test_round_trip_gives_identical_samples(policy, obs, tmp_path, text_encoder):
    policy.metadata["tasks"] = ["open the drawer"]
    path = policy.save(tmp_path / "p.pt")
    loaded = EmbeddedPolicy.load(path, text_encoder=text_encoder)
    assert loaded.config == policy.config
    assert loaded.metadata["tasks"] == ["open the drawer"]
    for a, b in zip(
        policy.processor.state_dict().values(), loaded.processor.state_dict().values(), strict=True
    ):
        if isinstance(a, dict):
            for k in a:
                assert torch.equal(a[k], b[k])
    noise = torch.randn(15, 32)
    assert torch.equal(
        policy.sample_actions(obs, noise=noise, prompt="open the drawer"),
        loaded.sample_actions(obs, noise=noise, prompt="open the drawer"),
    )
    # a run folder resolves to its last.pt
    policy.save(tmp_path / "run" / "last.pt")
    assert EmbeddedPolicy.load(tmp_path / "run", text_encoder=text_encoder).config == policy.config


def test_missing_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="assistron policy train"):
        EmbeddedPolicy.load(tmp_path / "nope.pt")


def test_corrupt_checkpoint(policy, tmp_path):
    path = policy.save(tmp_path / "p.pt")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="corrupt or truncated"):
        EmbeddedPolicy.load(path)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt or truncated"):
        EmbeddedPolicy.load(tmp_path / "junk.pt")
    torch.save({"format": "something.else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an embedded-policy checkpoint"):
        EmbeddedPolicy.load(tmp_path / "other.pt")


def test_wrong_action_layout(text_encoder, tmp_path):
    cfg = tiny_config(layout=ActionLayout(horizon=10, action_dim=32, executed_dims=8))
    path = EmbeddedPolicy(cfg, text_encoder=text_encoder).save(tmp_path / "h10.pt")
    with pytest.raises(ValueError, match="action layout"):
        EmbeddedPolicy.load(path)
    ok = EmbeddedPolicy.load(path, expected_layout=cfg.layout, text_encoder=text_encoder)
    assert ok.layout.horizon == 10


def test_inconsistent_or_newer_checkpoint(policy, tmp_path):
    ckpt = policy.checkpoint_dict()
    ckpt["version"] = 99
    torch.save(ckpt, tmp_path / "new.pt")
    with pytest.raises(ValueError, match="upgrade assistron"):
        load_checkpoint(tmp_path / "new.pt")
    ckpt = policy.checkpoint_dict()
    ckpt["config"] = EmbeddedPolicyConfig(image_size=32, width=64, heads=2).to_dict()
    torch.save(ckpt, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="do not match its config"):
        EmbeddedPolicy.load(tmp_path / "bad.pt")


def test_shipped_checkpoint_loads_and_samples(text_encoder):
    assert DEFAULT_CHECKPOINT.exists(), "the package ships its default checkpoint"
    import numpy as np

    policy = EmbeddedPolicy.load(text_encoder=text_encoder)
    assert policy.layout == ActionLayout() and policy.processor.image_hw == (224, 224)
    assert "open the drawer" in policy.metadata["tasks"]
    obs = {
        "exterior_image": np.zeros((224, 224, 3), np.uint8),
        "wrist_image": np.zeros((224, 224, 3), np.uint8),
        "joint_position": np.array([0.0, -0.3, 0.0, -2.2, 0.0, 0.33, 0.0], np.float32),
        "gripper_position": np.zeros(1, np.float32),
    }
    actions = policy.unnormalize(policy.sample_actions(obs, prompt="open the drawer"))
    assert actions.shape == (15, 8) and torch.isfinite(actions).all()
    assert actions[:, :7].abs().max() < 3.0  # within the Franka's joint-velocity limits


# --------------------------------------------------------------- untrusted files (never run code)


def _write_payload(path: Path, how: str, container: str, marker: Path) -> None:
    evil = UnsafePickle(marker, how)
    if container == "torch-zip":  # a checkpoint-looking dict with the payload inside
        torch.save({"format": "assistron.policies.embedded", "version": 1, "x": evil}, path)
    elif container == "torch-legacy":
        torch.save({"model": evil}, path, _use_new_zipfile_serialization=False)
    else:  # a bare pickle named .pt
        path.write_bytes(pickle.dumps(evil))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")
@pytest.mark.parametrize("container", ["torch-zip", "torch-legacy", "pickle"])
@pytest.mark.parametrize("how", ["os.system", "exec", "open"])
def test_malicious_checkpoint_never_runs_code(tmp_path: Path, how: str, container: str) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    _write_payload(path, how, container, marker)
    with pytest.raises(ConfigError, match="pickled Python objects") as exc:
        EmbeddedPolicy.load(path)
    assert "never runs code" in str(exc.value) and str(path) in str(exc.value)
    with pytest.raises(ConfigError, match="pickled Python objects"):
        load_checkpoint(path, expected_layout=None)
    assert not marker.exists()
    # the payload is live: an unsafe loader does run it (so the refusal above is what saved us)
    if container == "pickle":
        with contextlib.suppress(Exception):
            pickle.loads(path.read_bytes())
    else:
        with contextlib.suppress(Exception):
            torch.load(path, weights_only=False)
    assert marker.exists()


def test_load_errors_are_user_errors(policy, tmp_path: Path) -> None:
    """The CLI prints UserErrors without a traceback; these were bare ValueError/FileNotFound."""
    with pytest.raises(MissingFileError, match="assistron policy train"):
        load_checkpoint(tmp_path / "nope.pt")
    path = policy.save(tmp_path / "p.pt")
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ConfigError, match="corrupt"):
        load_checkpoint(path)
    assert issubclass(ConfigError, UserError) and issubclass(ConfigError, ValueError)


def test_bit_flip_in_weights_is_caught(policy, tmp_path: Path) -> None:
    """torch.load does not check the zip CRC32s; the loader does."""
    path = policy.save(tmp_path / "p.pt")
    with zipfile.ZipFile(path) as z:
        info = max(z.infolist(), key=lambda i: i.file_size)
    data = bytearray(path.read_bytes())
    head = info.header_offset  # local header: name and extra lengths at bytes 26..30
    start = head + 30 + int.from_bytes(data[head + 26 : head + 28], "little")
    start += int.from_bytes(data[head + 28 : head + 30], "little")
    data[start + 5] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ConfigError, match=r"CRC32 mismatch in '.*data/\d+'"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda c: c["model"]["action_out.weight"].fill_(float("nan")), "NaN or Inf"),
        (lambda c: c["processor"]["state_stats"]["q99"].fill_(-5.0), "q99 < q01"),
        (lambda c: c.__setitem__("action_layout", "15x32"), "'action_layout' must be a dict"),
        (lambda c: c["config"]["layout"].__setitem__("horizon", 10), "differs from the config"),
        (lambda c: c["config"].__setitem__("width", 2**40), r"config.width = .* must be"),
        (lambda c: c["config"].__setitem__("max_period", float("inf")), "positive finite"),
        (lambda c: c["processor"].__setitem__("latent", torch.zeros(3)), "latent must be"),
        (lambda c: c.__setitem__("metadata", "notes"), "'metadata' must be a dict"),
        (lambda c: c["model"].pop("action_in.bias"), r"Missing key\(s\).*action_in.bias"),
    ],
)
def test_inconsistent_contents_are_clear_errors(policy, tmp_path: Path, edit, match) -> None:
    """Found by tests/fuzz/test_fuzz_checkpoint.py: each loaded silently wrong or crashed."""
    ckpt = policy.checkpoint_dict()
    edit(ckpt)
    torch.save(ckpt, tmp_path / "x.pt")
    with pytest.raises(ConfigError, match=match):
        EmbeddedPolicy.load(tmp_path / "x.pt")


def test_foreign_text_encoder_needs_an_explicit_encoder(policy, tmp_path: Path) -> None:
    ckpt = policy.checkpoint_dict()
    ckpt["text_encoder"] = "bert-base-uncased"
    torch.save(ckpt, tmp_path / "bert.pt")
    with pytest.raises(ConfigError, match="pass text_encoder="):
        EmbeddedPolicy.load(tmp_path / "bert.pt")
    loaded = EmbeddedPolicy.load(tmp_path / "bert.pt", text_encoder=policy.text_encoder)
    assert loaded.config == policy.config


@pytest.mark.parametrize(
    "cfg",
    [
        tiny_config(),
        EmbeddedPolicyConfig(),
        EmbeddedPolicyConfig(
            width=64,
            heads=2,
            depth=2,
            cameras=("a", "b", "c"),
            mlp_ratio=3.0,
            image_size=96,
            vision_channels=(8, 16, 24, 40),
        ),
    ],
)
def test_parameter_count_from_config_is_exact(cfg) -> None:
    """The loader refuses oversized configs from this count (before building the network)."""
    from assistron.policies.embedded import EmbeddedFlowModel
    from assistron.policies.embedded.policy import model_parameter_count

    real = sum(v.numel() for v in EmbeddedFlowModel(cfg).state_dict().values())
    assert model_parameter_count(cfg) == real


def test_oversized_config_is_refused_before_building(policy, tmp_path: Path) -> None:
    ckpt = policy.checkpoint_dict()
    ckpt["config"]["width"], ckpt["config"]["depth"] = 8192, 64  # ~100 GB of float32
    torch.save(ckpt, tmp_path / "big.pt")
    with pytest.raises(ConfigError, match=r"describes a network of [\d,]+ parameters"):
        EmbeddedPolicy.load(tmp_path / "big.pt")


def test_loading_does_not_import_triton() -> None:
    """Importing triton after an EGL context segfaults (assistron.util.gl); a policy load must not
    import it (torch.device('meta') would, through torch._dynamo)."""
    import subprocess
    import sys

    code = (
        "import sys, torch; from assistron.policies.embedded import EmbeddedPolicy; "
        "EmbeddedPolicy.load(); print(sorted(m for m in ('triton', 'torch._dynamo') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
