"""Checkpoint round trip and the errors that name their fix."""

from __future__ import annotations

import pytest
import torch

from assistron.policies.embedded import (
    DEFAULT_CHECKPOINT,
    ActionLayout,
    EmbeddedPolicy,
    load_checkpoint,
    tiny_config,
)
from assistron.policies.embedded.config import EmbeddedPolicyConfig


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
