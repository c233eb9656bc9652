"""The LeRobot backend on lerobot's real pi0.5 and SmolVLA code, tiny and random (no weights,
no downloads): unguided chunks are lerobot's own, guidance inside lerobot's loop is the core's
guided sampler on lerobot's velocity field, and pi0.5's 50 x 32 chunks run through the loop."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from assistron.core.flow import sample
from assistron.core.guidance import Measurement, guided_sample
from assistron.core.interfaces import ChunkRequest, Guidance, Mode
from assistron.errors import ConfigError, MissingFileError
from assistron.policies.lerobot import (
    LeRobotFlowPolicy,
    ObservationMap,
    PosteriorDenoiser,
    load_backend,
)
from assistron.policies.registry import make_policy
from assistron.sim.robot import SimRobot
from assistron.testing.lerobot import (
    droid_stats,
    offline_smolvlm_processor,
    tiny_pi05,
    tiny_smolvla,
)

PROMPT = "open the drawer"
QD = np.array([0.3, -0.2, 0.1, 0.05, 0.4, -0.1, 0.2])  # the user's joint velocity, rad/s


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def pi05(one_thread):
    return tiny_pi05(seed=0)


@pytest.fixture(scope="module")
def smolvla(one_thread):
    return tiny_smolvla(seed=0)


@pytest.fixture(params=["pi05", "smolvla"])
def policy(request) -> LeRobotFlowPolicy:
    return request.getfixturevalue(request.param)


def observation(seed: int = 0, hw: tuple[int, int] = (60, 80)) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "exterior_image": rng.integers(0, 256, (*hw, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (*hw, 3), dtype=np.uint8),
        "joint_position": rng.uniform(-1, 1, 7).astype(np.float32),
        "gripper_position": np.array([0.2], np.float32),
    }


def noise(seed: int = 1) -> torch.Tensor:
    return torch.randn(50, 32, generator=torch.Generator().manual_seed(seed))


def lerobot_chunk(p: LeRobotFlowPolicy, obs: dict, eps: torch.Tensor) -> np.ndarray:
    """lerobot's own inference, written out here: frame -> preprocessor -> predict_action_chunk
    -> postprocessor, the first 8 action dims."""
    frame = {
        "observation.images.exterior_image_1_left": obs["exterior_image"],
        "observation.images.wrist_image_left": obs["wrist_image"],
    }
    frame = {
        k: torch.from_numpy(v).float().div(255).permute(2, 0, 1)[None] for k, v in frame.items()
    }
    state = np.concatenate([obs["joint_position"], obs["gripper_position"]])
    frame["observation.state"] = torch.from_numpy(state)[None]
    batch = p.preprocessor({**frame, "task": PROMPT})
    chunk = p.policy.predict_action_chunk(batch, noise=eps[None])
    return p.postprocessor(chunk)[0, :, :8].numpy().astype(np.float64)


def plan(p, guidance=None, eps=None, obs=None, **kw) -> np.ndarray:
    eps = noise() if eps is None else eps
    return p.plan(ChunkRequest(obs or observation(), PROMPT, guidance, noise=eps, **kw))


def error_to_user(chunk: np.ndarray) -> float:
    return float(np.abs(chunk[:, :7] - QD).mean())


# ------------------------------------------------------------------ layout and statistics
def test_pi05_layout_and_measurement_use_the_checkpoints_own_statistics(pi05):
    lay = pi05.layout
    assert (lay.horizon, lay.action_dim, lay.executed_dims, lay.fps) == (50, 32, 8, 15.0)
    q = droid_stats("quantiles")["action"]  # the stats tiny_pi05's processors were built with
    norm = pi05.measurement_normalizer
    torch.testing.assert_close(norm.offset, ((q["q01"] + q["q99"]) / 2).double())
    torch.testing.assert_close(norm.half_range, ((q["q99"] - q["q01"]) / 2).double())
    u, sigma = pi05.normalized_guidance(ChunkRequest(observation(), PROMPT, Guidance(QD, 0.01)))
    assert u.shape == sigma.shape == (50, 32)
    assert torch.isinf(sigma[:, 7:]).all()  # gripper (not pressed) and padded dims: unguided
    torch.testing.assert_close(sigma[0, :7], 0.01 / norm.half_range[:7].float() ** 2)


# ------------------------------------------------------------------ (a) unguided = lerobot's
def test_unguided_and_idle_plans_are_lerobots_own_chunk(policy):
    obs, eps = observation(), noise()
    want = lerobot_chunk(policy, obs, eps)
    assert np.array_equal(plan(policy, eps=eps), want)
    idle = Guidance(np.zeros(7), 0.005)  # I_user = 0: plain inference
    assert np.array_equal(plan(policy, idle, eps=eps), want)
    # the chunk depends on what the model sees (the tiny random model is not trivial)
    assert not np.allclose(plan(policy, eps=eps, obs=observation(seed=5)), want, atol=1e-3)


def test_noise_is_drawn_from_the_request_generator(policy):
    drawn = policy.plan(
        ChunkRequest(observation(), PROMPT, generator=torch.Generator().manual_seed(7))
    )
    eps = torch.randn(50, 32, generator=torch.Generator().manual_seed(7))
    assert np.array_equal(drawn, plan(policy, eps=eps))


@pytest.mark.parametrize("jacobian", ["identity", "vjp"])
def test_unmeasured_guidance_in_lerobots_loop_changes_nothing(policy, jacobian):
    """Sigma_u = inf everywhere: the RTC hook is on, guided_velocity runs, and the chunk is
    bit-identical to lerobot's unguided predict_action_chunk from the same noise."""
    batch, eps = policy.encode(observation(), PROMPT), noise()[None]
    rtc_before = (policy.policy.config.rtc_config, policy.policy.model.rtc_processor)
    plain = policy.policy.predict_action_chunk(dict(batch), noise=eps)
    u = torch.randn(50, 32)  # finite, ignored where unmeasured
    m = Measurement.make(u, torch.full((50, 32), float("inf")))
    seam = policy.sample(batch, eps, 10, PosteriorDenoiser(m, jacobian))
    assert torch.equal(seam, plain)
    assert (policy.policy.config.rtc_config, policy.policy.model.rtc_processor) == rtc_before


@pytest.mark.parametrize("guided", [False, True])
def test_rtc_prefix_and_guidance_in_lerobots_loop_are_the_core_s(policy, guided):
    """Asynchronous execution: the executing chunk's rest goes in as LeRobot's own
    prev_chunk_left_over (its RTCProcessor inpaints it) and the person's command, placed after
    the delay, adds posterior guidance in the same Euler step; the chunk equals the core's
    prefix-guided (and guided) sampler on lerobot's exported velocity field."""
    from assistron.core.guidance import guided_velocity, prefix_guided_velocity
    from assistron.policies.base import prefix_target

    obs, eps, delay = observation(), noise(), 3
    prefix = plan(policy)[20:40] + 0.3  # a previous chunk's rest, not what the model would say
    guidance = Guidance(QD, 0.005, start=delay) if guided else None
    request = ChunkRequest(
        obs, PROMPT, guidance, noise=eps, prefix=prefix, inference_delay=delay, execution_horizon=10
    )
    chunk = policy.plan(request)
    lay = policy.layout
    target, weights = prefix_target(
        prefix, lay.horizon, lay.executed_dims, policy.robot_normalizer(), delay, 10
    )
    shape = (lay.horizon, lay.action_dim)
    full_t, full_w = torch.zeros(shape), torch.zeros(shape)
    full_t[:20, :8], full_w[:, :] = target[:20], weights[:, :1]  # RTC weights every dim
    field = prefix_guided_velocity(policy.velocity_fn(policy.encode(obs, PROMPT)), full_t, full_w)
    if guided:
        field = guided_velocity(field, *policy.normalized_guidance(request))
    with torch.no_grad():
        core = sample(field, eps[None], 10)
    np.testing.assert_allclose(chunk, policy.unnormalize(core).numpy(), rtol=1e-4, atol=1e-4)
    plain = plan(policy)

    def miss(c: np.ndarray) -> float:  # distance to the frozen steps
        return float(np.abs(c[:delay] - prefix[:delay]).max())

    assert miss(chunk) < miss(plain)


# ------------------------------------------------------------------ (b) guidance = the core's
def test_the_exported_velocity_field_reproduces_lerobots_sampler(policy):
    """Paper convention (t = 0 noise) on lerobot's field: Assistron's Euler = lerobot's chunk."""
    batch, eps = policy.encode(observation(), PROMPT), noise()[None]
    field = policy.velocity_fn(batch)
    with torch.no_grad():
        ours = sample(field, eps, 10)[..., :8]
    torch.testing.assert_close(ours, policy.policy.predict_action_chunk(dict(batch), noise=eps))


@pytest.mark.parametrize("jacobian", ["identity", "vjp"])
def test_guidance_inside_lerobots_loop_is_the_core_guided_sample(policy, jacobian):
    obs, eps = observation(), noise()
    guidance = Guidance(QD, 0.005, params={"jacobian": jacobian})
    request = ChunkRequest(obs, PROMPT, guidance, noise=eps)
    u, sigma = policy.normalized_guidance(request)
    batch = policy.encode(obs, PROMPT)
    with torch.no_grad():
        core = guided_sample(policy.velocity_fn(batch), eps[None], u, sigma, 10, jacobian)
    denoiser = PosteriorDenoiser(Measurement.make(u, sigma), jacobian)
    in_loop = policy.sample(batch, eps[None], 10, denoiser)
    torch.testing.assert_close(in_loop, core[..., :8], rtol=1e-5, atol=1e-5)
    guided = policy.plan(request)
    np.testing.assert_allclose(guided, policy.unnormalize(core).numpy(), rtol=1e-5, atol=1e-5)
    assert error_to_user(guided) < 0.2 * error_to_user(lerobot_chunk(policy, obs, eps))


def test_guidance_strength_grows_as_sigma_u_shrinks(policy):
    errors = [error_to_user(plan(policy, Guidance(QD, var))) for var in (1.0, 0.1, 0.01, 1e-3)]
    unguided = error_to_user(plan(policy))
    assert unguided > errors[0] and all(a > b for a, b in itertools.pairwise(errors))


@pytest.mark.parametrize(
    ("blender", "params"),
    [("linear", {"alpha": 1.0}), ("diffusion", {"gamma": 0.0}), ("direct", {})],
)
def test_full_authority_blends_execute_the_command_in_robot_units(policy, blender, params):
    """The command goes through the checkpoint's normalization and back exactly."""
    chunk = plan(policy, Guidance(QD, 0.005, gripper=1.0, blender=blender, params=params))
    np.testing.assert_allclose(chunk[:, :7], np.tile(QD, (50, 1)), atol=1e-5)
    np.testing.assert_allclose(chunk[:, 7], 1.0, atol=1e-5)


def test_half_authority_blends_sit_between_the_policy_and_the_user(pi05):
    unguided = plan(pi05)
    linear = plan(pi05, Guidance(QD, 0.005, blender="linear", params={"alpha": 0.5}))
    np.testing.assert_allclose(linear[:, :7], (unguided[:, :7] + QD) / 2, atol=1e-5)
    diffusion = plan(pi05, Guidance(QD, 0.005, blender="diffusion", params={"gamma": 0.5}))
    assert np.all(np.isfinite(diffusion)) and not np.allclose(diffusion, unguided, atol=1e-3)


def test_action_indices_pick_and_order_the_executed_dims(pi05):
    reordered = ObservationMap(action_indices=(6, 5, 4, 3, 2, 1, 0, 7))
    p = LeRobotFlowPolicy(pi05.policy, pi05.preprocessor, pi05.postprocessor, reordered)
    assert np.array_equal(plan(p), plan(pi05)[:, [6, 5, 4, 3, 2, 1, 0, 7]])
    chunk = plan(p, Guidance(QD, 0.005, blender="linear", params={"alpha": 1.0}))
    np.testing.assert_allclose(chunk[:, :7], np.tile(QD, (50, 1)), atol=1e-5)


# ------------------------------------------------------------------ observation mapping
def test_missing_observation_keys_and_cameras_name_the_fix(pi05):
    obs = observation()
    del obs["wrist_image"]
    with pytest.raises(ValueError, match="wrist_image"):
        plan(pi05, obs=obs)
    with pytest.raises(ValueError, match=r"state has 8 dims .* give 9"):
        plan(pi05, obs={**observation(), "gripper_position": np.array([0.2, 0.3], np.float32)})
    with pytest.raises(ConfigError, match="ObservationMap"):
        top = ObservationMap(cameras={"exterior_image": "observation.images.top"})
        LeRobotFlowPolicy(pi05.policy, pi05.preprocessor, pi05.postprocessor, top)


# ------------------------------------------------------------------ (c) the loop
def test_pi05_chunks_run_through_the_loops_auto_and_assist_ticks(pi05):
    from assistron.control.loop import LoopConfig, SharedAutonomyLoop
    from assistron.sim import scene as S
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.ik import IKConfig, TwistIK
    from assistron.teleop.mapping import axes_from_controls
    from assistron.teleop.person import PersonInput

    class LowDetector:
        def predict(self, wrist_image, gripper_open):
            return 0.1

    frames = [axes_from_controls()] * 12 + [axes_from_controls(left=(0.0, 1.0))] * 6
    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    try:
        ik = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE), method="dls")
        cfg = LoopConfig(open_loop_steps=10)
        user = PersonInput(ScriptedTeleop(frames))
        loop = SharedAutonomyLoop(
            SimRobot(env), pi05, LowDetector(), user, ik, config=cfg, prompt=PROMPT
        )
        loop.reset(seed=0)
        plans = []
        loop.on_plan, loop.explain_plans = plans.append, True
        recs = [loop.step() for _ in frames]
    finally:
        env.close()
    auto = [r for r in recs if r.mode is Mode.AUTO]
    assist = [r for r in recs if r.mode is Mode.ASSIST]
    assert len(auto) == 12 and len(assist) == 6
    assert [r.replanned for r in auto] == [i % 10 == 0 for i in range(12)]
    assert sum(r.replanned for r in assist) == 3  # guided re-plan every 2 ticks
    assert all(np.all(np.isfinite(r.executed)) for r in recs)
    chunks = [e.chunk for e in plans if e.mode is Mode.AUTO]
    assert len(chunks) == 2  # AUTO commands the planned chunk's steps, one per tick, in order
    steps = np.concatenate([chunks[0][:10, :7], chunks[1][:2, :7]])
    assert np.array_equal(np.array([r.action[:7] for r in auto]), steps)
    guided = [e for e in plans if e.guidance is not None]
    assert len(guided) == 3 and all(e.chunk.shape == (50, 8) for e in guided)
    for e in guided:  # the guided chunk follows the user's IK command; lerobot's does not
        qd = e.guidance.qd
        assert np.abs(e.chunk[:, :7] - qd).mean() < 0.2 * np.abs(e.unguided[:, :7] - qd).mean()


# ------------------------------------------------------------------ loading
def test_a_saved_checkpoint_loads_through_the_registry(smolvla, tmp_path):
    p = tiny_smolvla(seed=3, workdir=tmp_path / "vlm")  # its backbone config/tokenizer persist
    ckpt = tmp_path / "pretrained_model"
    p.policy.save_pretrained(ckpt)
    p.preprocessor.save_pretrained(ckpt)
    p.postprocessor.save_pretrained(ckpt)
    with offline_smolvlm_processor():
        loaded = make_policy(f"lerobot:{ckpt}", device="cpu")
    assert isinstance(loaded, LeRobotFlowPolicy) and loaded.layout == p.layout
    request = Guidance(QD, 0.005)
    assert np.array_equal(plan(loaded), plan(p))
    assert np.array_equal(plan(loaded, request), plan(p, request))


def test_loader_errors_name_the_fix(tmp_path, monkeypatch):
    import huggingface_hub.constants

    with pytest.raises(ConfigError, match="lerobot:PATH_OR_HUB_ID"):
        load_backend(None)
    with pytest.raises(MissingFileError, match="no LeRobot checkpoint"):
        load_backend(str(tmp_path / "missing"))
    with pytest.raises(MissingFileError, match=r"no config\.json"):
        load_backend(str(tmp_path))
    (tmp_path / "config.json").write_text(json.dumps({"type": "act"}))
    with pytest.raises(ConfigError, match="pi05, pi0, smolvla"):
        load_backend(str(tmp_path))
    (tmp_path / "config.json").write_text(json.dumps({"type": "no-such-policy"}))
    with pytest.raises(ConfigError, match="not a config this lerobot"):
        load_backend(str(tmp_path))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)  # never the network
    with pytest.raises(ConfigError, match="hf download someone/no-such-pi05"):
        load_backend("someone/no-such-pi05")


def test_a_fresh_process_imports_lerobot_only_to_load(tmp_path):
    """The embedded default never pays for lerobot; a load registers lerobot's policy types."""
    (tmp_path / "config.json").write_text(json.dumps({"type": "act"}))
    code = (
        "import sys, assistron.policies.lerobot as backend\n"
        "print('lerobot' in sys.modules)\n"
        f"try:\n    backend.load_backend({str(tmp_path)!r})\n"
        "except Exception as exc:\n    print(type(exc).__name__, exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    imported, error = out.stdout.strip().splitlines()
    assert imported == "False"
    assert error.startswith("ConfigError") and "'act' policy" in error
