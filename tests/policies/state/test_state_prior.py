"""The privileged-state prior (rung (c)): layout, features, checkpoints, guidance, and the
shipped checkpoint through the policy registry on a real env observation (its demonstrations and
training: tests/policies/training/state/test_state_training.py)."""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import assistron.sim
from assistron.core.interfaces import ActionLayout, ChunkPolicy, ChunkRequest, Guidance
from assistron.errors import ConfigError, MissingFileError
from assistron.policies.embedded import tiny_config
from assistron.policies.embedded.policy import EmbeddedPolicy
from assistron.policies.embedded.processor import QuantileStats
from assistron.policies.state import (
    DEFAULT_CHECKPOINT,
    StateFlowModel,
    StatePriorConfig,
    StatePriorPolicy,
    StatePriorProcessor,
    count_parameters,
    load_state_checkpoint,
    tiny_state_config,
)
from assistron.policies.state.features import (
    OBJECT_ROWS,
    object_slice,
    raw_features,
)
from assistron.policies.state.model import model_parameter_count
from assistron.sim import scene as S
from assistron.sim.env import EnvConfig

PROMPT = "open the drawer"


@pytest.fixture(scope="module")
def env():
    e = gym.make(
        assistron.sim.ENV_ID, config=EnvConfig(render_exterior=False, render_wrist=False)
    ).unwrapped
    yield e
    e.close()


@pytest.fixture(scope="module")
def env_obs(env) -> dict:
    obs, _ = env.reset(seed=0)
    return dict(obs)


def tiny_policy(text_encoder, seed: int = 0) -> StatePriorPolicy:
    """Tiny prior with perturbed weights (the zero-initialised output layers would give v = 0)
    and non-trivial action statistics."""
    torch.manual_seed(seed)
    cfg = tiny_state_config()
    e = cfg.layout.executed_dims
    stats = QuantileStats(
        q01=-torch.linspace(0.5, 2.0, e),
        q99=torch.linspace(0.3, 1.5, e),
        mean=torch.zeros(e),
        std=torch.ones(e),
    )
    stats.q01[-1], stats.q99[-1] = 0.0, 1.0
    policy = StatePriorPolicy(cfg, StatePriorProcessor(cfg, stats), text_encoder=text_encoder)
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return policy.eval_mode()


def test_layout_and_chunk_policy_conformance(text_encoder, env_obs):
    policy = tiny_policy(text_encoder)
    assert isinstance(policy, ChunkPolicy)
    assert policy.layout == ActionLayout() == EmbeddedPolicy(tiny_config()).layout
    assert policy.privileged is True
    gen = torch.Generator().manual_seed(0)
    chunk = policy.plan(ChunkRequest(env_obs, PROMPT, generator=gen))
    assert chunk.shape == (15, 8) and chunk.dtype == np.float64 and np.isfinite(chunk).all()
    # the padded dims end at exactly zero (the embedded policy's pad_mode="zeros")
    full = policy.sample_actions(env_obs, noise=torch.randn(15, 32), prompt=PROMPT)
    assert full.shape == (15, 32)
    assert float(full[:, 8:].abs().max()) < 1e-5
    assert float(full[:, :8].abs().max()) > 1e-3


def test_needs_the_privileged_object_poses(text_encoder, env_obs):
    policy = tiny_policy(text_encoder)
    visible = {k: v for k, v in env_obs.items() if k != "object_poses"}
    with pytest.raises(ValueError, match="object_poses"):
        policy.plan(ChunkRequest(visible, PROMPT))


def test_features_use_forward_kinematics_and_relative_positions(env, env_obs):
    feats, present = raw_features(
        env_obs["joint_position"], env_obs["gripper_position"], env_obs["object_poses"]
    )
    assert feats.shape == (1, StatePriorConfig().feature_dim) and present.all()
    tcp = env.data.site_xpos[env.model.site(S.TCP_SITE).id]
    np.testing.assert_allclose(feats[0, 8:11], tcp, atol=1e-5)  # FK on the policy's own model
    rot = env.data.site_xmat[env.model.site(S.TCP_SITE).id].reshape(3, 3)
    np.testing.assert_allclose(feats[0, 11:17], rot[:, :2].T.reshape(6), atol=1e-5)
    for k, _name in enumerate(OBJECT_ROWS):
        block = feats[0, object_slice(k)]
        pos = env_obs["object_poses"][k, :3]
        assert block[0] == 1.0
        np.testing.assert_allclose(block[1:4], pos, atol=1e-6)
        np.testing.assert_allclose(block[4:7], pos - tcp, atol=1e-5)
    # yawing an object about z moves only its rotation columns, as cos/sin of the yaw
    poses = env_obs["object_poses"].copy()
    poses[0, 3:] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]  # yaw 0.6 rad
    f2, _ = raw_features(env_obs["joint_position"], env_obs["gripper_position"], poses)
    rot_cols = f2[0, object_slice(0)][7:]
    c, s = np.cos(0.6), np.sin(0.6)
    np.testing.assert_allclose(rot_cols, [c, s, 0, -s, c, 0], atol=1e-6)
    # an object parked under the floor is absent: flag 0 and zeroed normalized features
    poses[2, :3] = (-2.8, 2.6, -0.7)
    f3, present3 = raw_features(env_obs["joint_position"], env_obs["gripper_position"], poses)
    assert present3[0].tolist() == [True, True, False, True, True]
    cfg = StatePriorConfig()
    rows = np.concatenate([feats, f2, f3])
    proc = StatePriorProcessor.from_data(cfg, np.zeros((3, 8)), rows)
    norm = proc.normalize_features(f3)
    marker = norm[0, object_slice(2)]
    assert float(marker[0]) == -1.0 and torch.all(marker[1:] == 0)
    assert float(norm[0, object_slice(0)][0]) == 1.0
    assert torch.all(norm.abs() <= cfg.feature_clip)


def test_round_trip_gives_bit_identical_chunks(text_encoder, env_obs, tmp_path):
    policy = tiny_policy(text_encoder)
    policy.metadata["tasks"] = [PROMPT]
    path = policy.save(tmp_path / "p.pt")
    loaded = StatePriorPolicy.load(path, text_encoder=text_encoder)
    assert loaded.config == policy.config and loaded.metadata["tasks"] == [PROMPT]
    noise = torch.randn(15, 32)
    for guidance in (None, Guidance(np.full(7, 0.2))):
        a = policy.plan(ChunkRequest(env_obs, PROMPT, guidance, noise=noise))
        b = loaded.plan(ChunkRequest(env_obs, PROMPT, guidance, noise=noise))
        assert np.array_equal(a, b)
    policy.save(tmp_path / "run" / "last.pt")  # a run folder resolves to its last.pt
    assert (
        StatePriorPolicy.load(tmp_path / "run", text_encoder=text_encoder).config == policy.config
    )


def test_refuses_corrupt_foreign_and_inconsistent_checkpoints(text_encoder, tmp_path):
    policy = tiny_policy(text_encoder)
    path = policy.save(tmp_path / "p.pt")
    data = path.read_bytes()
    with pytest.raises(MissingFileError, match=r"benchmarks/state_prior\.py"):
        StatePriorPolicy.load(tmp_path / "nope.pt")
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match="corrupt"):
        StatePriorPolicy.load(tmp_path / "cut.pt")
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x10  # inside a weight: the zip CRC catches it
    (tmp_path / "flip.pt").write_bytes(bytes(flipped))
    with pytest.raises(ConfigError, match="corrupt"):
        StatePriorPolicy.load(tmp_path / "flip.pt")
    emb = EmbeddedPolicy(tiny_config()).save(tmp_path / "embedded.pt")
    with pytest.raises(ConfigError, match="embedded"):
        StatePriorPolicy.load(emb)
    ckpt = torch.load(path, weights_only=True)
    cases = {
        "newer.pt": ({**ckpt, "version": 99}, "upgrade assistron"),
        "fmt.pt": ({**ckpt, "format": "something.else"}, "not a state-prior checkpoint"),
        "nomodel.pt": ({k: v for k, v in ckpt.items() if k != "model"}, "lacks 'model'"),
        "weights.pt": (
            {**ckpt, "model": {k: v for i, (k, v) in enumerate(ckpt["model"].items()) if i > 0}},
            "parameters",
        ),
        "stats.pt": (
            {**ckpt, "processor": {**ckpt["processor"], "feature_stats": {}}},
            "feature_stats",
        ),
        "width.pt": ({**ckpt, "config": {**ckpt["config"], "width": 10**9}}, "config.width"),
    }
    for name, (bad, match) in cases.items():
        torch.save(bad, tmp_path / name)
        with pytest.raises(ConfigError, match=match):
            StatePriorPolicy.load(tmp_path / name)
    # another action layout is refused unless the caller accepts it
    other = StatePriorPolicy(tiny_state_config(layout=ActionLayout(horizon=10)))
    other_path = other.save(tmp_path / "h10.pt")
    with pytest.raises(ConfigError, match="action layout"):
        StatePriorPolicy.load(other_path)
    assert StatePriorPolicy.load(other_path, expected_layout=None).layout.horizon == 10
    # a file holding pickled Python objects is never unpickled
    (tmp_path / "evil.pt").write_bytes(pickle.dumps({"format": Path("x")}, protocol=2))
    with pytest.raises(ConfigError):
        StatePriorPolicy.load(tmp_path / "evil.pt")


@pytest.mark.parametrize("cfg", [StatePriorConfig(), tiny_state_config()])
def test_parameter_count_from_config_is_exact(cfg):
    assert model_parameter_count(cfg) == count_parameters(StateFlowModel(cfg))


@pytest.fixture(scope="module")
def shipped():
    if not DEFAULT_CHECKPOINT.is_file():
        pytest.fail(f"the shipped state prior {DEFAULT_CHECKPOINT} is missing")
    from assistron.assembly.system import load_policy

    return load_policy("state")  # the backend's default: the shipped checkpoint


def test_shipped_checkpoint_loads_through_the_registry(shipped, env_obs):
    from assistron.policies.registry import make_policy

    assert isinstance(shipped, StatePriorPolicy) and isinstance(shipped, ChunkPolicy)
    assert DEFAULT_CHECKPOINT.stat().st_size < 10 * 2**20
    assert "not a VLA" in shipped.metadata["privileged"]
    assert shipped.layout == ActionLayout()
    assert load_state_checkpoint(DEFAULT_CHECKPOINT)["privileged"] is True
    explicit = make_policy(f"state:{DEFAULT_CHECKPOINT}")
    noise = torch.randn(15, 32)
    a = shipped.plan(ChunkRequest(env_obs, PROMPT, noise=noise))
    b = explicit.plan(ChunkRequest(env_obs, PROMPT, noise=noise))
    assert a.shape == (15, 8) and np.isfinite(a).all() and np.array_equal(a, b)
    # the trained prior moves the arm from the reset scene (toward the drawer handle)
    assert np.abs(a[:8, :7]).mean() > 0.02


@pytest.mark.parametrize(("jacobian", "ratio"), [("identity", 0.3), ("vjp", 0.85)])
def test_guidance_through_plan_moves_the_chunk_toward_the_user(shipped, env_obs, jacobian, ratio):
    # measured on the shipped prior at seed 0, Sigma_u = 0.005: identity 0.32 -> 0.06 rad/s,
    # exact VJP 0.32 -> 0.24 (the trained prior is confident, so the exact posterior moves less)
    u = np.array([0.4, -0.3, 0.0, 0.3, 0.0, -0.3, 0.2])
    noise = torch.randn(15, 32, generator=torch.Generator().manual_seed(3))
    plain = shipped.plan(ChunkRequest(env_obs, PROMPT, noise=noise))
    guided = shipped.plan(
        ChunkRequest(
            env_obs, PROMPT, Guidance(u, 0.005, params={"jacobian": jacobian}), noise=noise
        )
    )
    before = np.abs(plain[:, :7] - u).mean()
    after = np.abs(guided[:, :7] - u).mean()
    assert after < ratio * before, (before, after)
    # a tighter user variance pulls harder
    tight = shipped.plan(
        ChunkRequest(env_obs, PROMPT, Guidance(u, 5e-4, params={"jacobian": jacobian}), noise=noise)
    )
    assert np.abs(tight[:, :7] - u).mean() < after
