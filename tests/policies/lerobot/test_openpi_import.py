"""`assistron policy import-openpi` on a tiny random pi0.5 written as openpi's JAX -> PyTorch
converter writes pi05_droid (openpi's key layout and norm_stats.json format; no downloads):
the imported folder loads as LeRobot's own PI05Policy with DROID's layout, its normalization
is openpi's, its chunks execute at DROID's scale and the user's command is normalized on it.

openpi itself is not installed here (only openpi_client): its normalization is written out
below from ``openpi/transforms.py`` (``Normalize._normalize_quantile`` and
``Unnormalize._unnormalize_quantile``) as the reference."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from assistron.app.cli import main
from assistron.core.action_space import DROID_RAD_PER_S
from assistron.core.interfaces import ActionLayout, ChunkRequest, Guidance
from assistron.errors import ConfigError, DataError, MissingFileError
from assistron.policies.lerobot import LeRobotFlowPolicy
from assistron.policies.lerobot.openpi import import_openpi, read_norm_stats, weight_shapes
from assistron.policies.registry import make_policy
from assistron.testing.lerobot import (
    save_pi05_tokenizer,
    tiny_pi05_architecture,
    write_openpi_checkpoint,
)

PROMPT = "open the drawer"
EPS = 1e-6  # openpi's quantile epsilon


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """openpi's converted folder (SRC), a tokenizer, and the imported checkpoint (OUT), the
    import run through the CLI."""
    root = tmp_path_factory.mktemp("openpi")
    src = write_openpi_checkpoint(root / "pi05_droid_pytorch", seed=0)
    tok = save_pi05_tokenizer(root / "tokenizer")
    out = root / "imported"
    with tiny_pi05_architecture():
        args = ["policy", "import-openpi", str(src), str(out), "--tokenizer", str(tok)]
        assert main([*args, "--speed", "1"]) == 0
    return src, tok, out


@pytest.fixture(scope="module")
def imported(folders) -> LeRobotFlowPolicy:
    with tiny_pi05_architecture():
        return make_policy(f"lerobot:{folders[2]}", device="cpu")


def openpi_stats(src):
    return read_norm_stats(src / "assets" / "droid" / "norm_stats.json")


def openpi_normalize(x, q01, q99):
    return (x - q01) / (q99 - q01 + EPS) * 2.0 - 1.0


def openpi_unnormalize(x, q01, q99):
    return (x + 1.0) / 2.0 * (q99 - q01 + EPS) + q01


def observation(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "exterior_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "joint_position": rng.uniform(-1.5, 1.5, 7),
        "gripper_position": np.array([0.3]),
    }


def noise(seed: int = 1) -> torch.Tensor:
    return torch.randn(15, 32, generator=torch.Generator().manual_seed(seed))


def model_units_chunk(p: LeRobotFlowPolicy, obs: dict, eps: torch.Tensor) -> np.ndarray:
    """LeRobot's own inference, written out: frame (exterior -> base_0_rgb, wrist ->
    left_wrist_0_rgb, no right wrist) -> preprocessor -> predict_action_chunk ->
    postprocessor: the checkpoint's 8 action dims in DROID's units."""
    frame = {
        "observation.images.base_0_rgb": obs["exterior_image"],
        "observation.images.left_wrist_0_rgb": obs["wrist_image"],
    }
    frame = {
        k: torch.from_numpy(v).float().div(255).permute(2, 0, 1)[None] for k, v in frame.items()
    }
    state = np.concatenate([obs["joint_position"], obs["gripper_position"]]).astype(np.float32)
    frame["observation.state"] = torch.from_numpy(state)[None]
    batch = p.preprocessor({**frame, "task": PROMPT})
    chunk = p.policy.predict_action_chunk(batch, noise=eps[None])
    return p.postprocessor(chunk)[0].numpy().astype(np.float64)


def droid_rule(model: np.ndarray, speed: float) -> np.ndarray:
    """DROID's rule written out: max-norm per step, x 3 rad/s x speed, gripper > 0.5."""
    joints = model[:, :7]
    peak = np.abs(joints).max(axis=1, keepdims=True)
    joints = np.where(peak > 1, joints / np.maximum(peak, 1), joints)
    return np.concatenate([joints * 3.0 * speed, (model[:, 7:8] > 0.5).astype(float)], axis=1)


def with_space(p: LeRobotFlowPolicy, speed: float) -> LeRobotFlowPolicy:
    return LeRobotFlowPolicy(
        p.policy, p.preprocessor, p.postprocessor, p.features, action_space="droid", speed=speed
    )


# ------------------------------------------------------------------ the folder
def test_the_import_writes_lerobots_pi05_with_droids_layout(folders, imported):
    src, _, out = folders
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["type"] == "pi05"
    assert (cfg["chunk_size"], cfg["n_action_steps"], cfg["max_action_dim"]) == (15, 15, 32)
    assert cfg["tokenizer_max_length"] == 200 and cfg["image_resolution"] == [224, 224]
    views = {k: v["shape"] for k, v in cfg["input_features"].items() if v["type"] == "VISUAL"}
    assert list(views) == [
        f"observation.images.{v}_0_rgb" for v in ("base", "left_wrist", "right_wrist")
    ]
    assert cfg["input_features"]["observation.state"]["shape"] == [8]
    assert cfg["output_features"]["action"]["shape"] == [8]
    assert (out / "model.safetensors").read_bytes() == (src / "model.safetensors").read_bytes()
    assert (out / "tokenizer").is_dir()  # the tokenizer travels with the checkpoint
    # and the folder names no path of the machine it was imported on (the --tokenizer folder)
    assert cfg["text_tokenizer_name"] == "google/paligemma-3b-pt-224"
    tok = folders[1]
    assert not [f.name for f in out.rglob("*.json") if str(tok) in f.read_text()]
    side = json.loads((out / "assistron.json").read_text())
    assert side["action_space"] == "droid" and side["speed"] == 1.0
    assert side["features"]["cameras"] == {
        "exterior_image": "observation.images.base_0_rgb",
        "wrist_image": "observation.images.left_wrist_0_rgb",
    }  # the right wrist is never fed: LeRobot masks it, as openpi's DroidInputs does
    assert imported.layout == ActionLayout(15, 32, 8, 15.0, action_space="droid", speed=1.0)
    assert imported.policy.config.image_features.keys() == views.keys()
    # openpi's file holds the tied embedding once (lm_head); LeRobot's conversion restores it
    vlm = imported.policy.model.paligemma_with_expert.paligemma
    embed = "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"
    assert embed not in weight_shapes(out / "model.safetensors")
    assert torch.equal(vlm.model.language_model.embed_tokens.weight, vlm.lm_head.weight)


# ------------------------------------------------------------------ statistics
def test_normalization_is_openpis_to_float32(folders, imported):
    """State: LeRobot's preprocessor against openpi's Normalize; actions: LeRobot's
    postprocessor against openpi's Unnormalize (the epsilon folded into q99 by the import)."""
    stats = openpi_stats(folders[0])
    s, a = stats["state"], stats["actions"]
    rng = np.random.default_rng(3)
    for _ in range(4):
        obs = observation(int(rng.integers(1000)))
        obs["joint_position"] = rng.uniform(s.q01[:7] - 0.2, s.q99[:7] + 0.2)
        batch = imported.encode(obs, PROMPT)
        state = np.concatenate([obs["joint_position"], obs["gripper_position"]])
        got = batch["observation.state"][0].double().numpy()
        want = openpi_normalize(state, s.q01, s.q99)
        np.testing.assert_allclose(got, want, rtol=0, atol=4e-7)  # float32 rounding only
    x = torch.from_numpy(rng.uniform(-1.2, 1.2, (15, 8))).float()
    got = imported.postprocessor(x[None])[0].double().numpy()
    np.testing.assert_allclose(
        got, openpi_unnormalize(x.double().numpy(), a.q01, a.q99), rtol=0, atol=4e-7
    )
    # the probe Assistron normalizes the user's command with is the same map
    ends = torch.tensor(np.stack([a.q01, a.q99]), dtype=torch.float64)
    normalized = imported.model_normalizer.normalize(ends)
    want = openpi_normalize(np.stack([a.q01, a.q99]), a.q01, a.q99)  # -1 and just below +1
    np.testing.assert_allclose(normalized.numpy(), want, rtol=0, atol=4e-7)


def test_the_statistics_round_trip_exactly(folders, imported):
    """What the processors hold, read back from OUT: openpi's q01 and q99 + 1e-6 (float32), for
    the state and the actions; LeRobot's normalizer maps them to -1 and +1 exactly."""
    from safetensors.torch import load_file

    stats, out = openpi_stats(folders[0]), folders[2]
    pre = load_file(next(out.glob("policy_preprocessor_*normalizer_processor.safetensors")))
    post = load_file(next(out.glob("policy_postprocessor_*normalizer_processor.safetensors")))
    for tensors in (pre, post):
        for key, name in (("state", "observation.state"), ("actions", "action")):
            q01, q99 = stats[key].q01, stats[key].q99
            assert np.array_equal(tensors[f"{name}.q01"].numpy(), q01.astype(np.float32))
            assert np.array_equal(tensors[f"{name}.q99"].numpy(), (q99 + EPS).astype(np.float32))
    s = pre["observation.state.q01"], pre["observation.state.q99"]
    for value, end in ((s[0], -1.0), (s[1], 1.0)):
        obs = observation()
        obs["joint_position"], obs["gripper_position"] = value[:7].double().numpy(), value[7:]
        got = imported.encode(obs, PROMPT)["observation.state"][0]
        assert torch.equal(got, torch.full((8,), end))


def test_without_the_folded_epsilon_lerobot_would_differ_by_it(folders, imported):
    """What the import corrects: LeRobot's quantile range is q99 - q01, openpi's + 1e-6."""
    a = openpi_stats(folders[0])["actions"]
    half_range = imported.model_normalizer.half_range.numpy()
    np.testing.assert_allclose(half_range, (a.q99 - a.q01 + EPS) / 2, rtol=1e-7, atol=0)
    unfolded = np.abs(half_range - (a.q99 - a.q01) / 2)
    assert np.all(unfolded > 0.3 * EPS)  # the epsilon is larger than float32's rounding here


# ------------------------------------------------------------------ DROID's scale
@pytest.mark.parametrize("speed", [1.0, 0.5])
def test_imported_chunks_execute_at_droids_scale(imported, speed):
    p = imported if speed == 1.0 else with_space(imported, speed)
    obs, eps = observation(), noise()
    model = model_units_chunk(p, obs, eps)
    got = p.plan(ChunkRequest(obs, PROMPT, noise=eps))
    np.testing.assert_allclose(got, droid_rule(model, speed), rtol=1e-12, atol=0)
    assert not np.allclose(got[:, :7], model[:, :7])  # not executed as rad/s


def test_a_model_action_of_one_executes_as_three_rad_per_s_times_speed(imported, monkeypatch):
    model = np.zeros((15, 8))
    model[:, 2] = 1.0  # joint 3 at DROID's 1.0, the others still, the gripper open
    normalized = imported.action_normalizer.normalize(torch.from_numpy(model)).float()
    monkeypatch.setattr(
        imported.policy, "predict_action_chunk", lambda batch, noise=None: normalized[None]
    )
    for speed in (1.0, 1 / 3):
        p = imported if speed == 1.0 else with_space(imported, speed)
        chunk = p.plan(ChunkRequest(observation(), PROMPT, noise=noise()))
        np.testing.assert_allclose(chunk[:, 2], DROID_RAD_PER_S * speed, rtol=1e-6)
        np.testing.assert_allclose(np.delete(chunk, 2, axis=1), 0.0, atol=1e-6)


# ------------------------------------------------------------------ guidance on it
def test_the_users_command_is_normalized_on_droids_scale(imported):
    qd = np.array([0.9, -0.6, 0.3, 0.0, 1.2, -0.3, 0.6])  # rad/s
    for speed in (1.0, 0.5):
        p = with_space(imported, speed)
        u, sigma = p.normalized_guidance(ChunkRequest(observation(), PROMPT, Guidance(qd, 0.01)))
        g = DROID_RAD_PER_S * speed
        off, hr = p.model_normalizer.offset[:7], p.model_normalizer.half_range[:7]
        want_u = (torch.from_numpy(qd) / g - off) / hr
        torch.testing.assert_close(u[0, :7].double(), want_u, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(sigma[0, :7].double(), 0.01 / g**2 / hr**2, rtol=1e-6, atol=0)
        assert torch.isinf(sigma[:, 7:]).all()


def test_guidance_executes_the_command_in_rad_per_s_and_vanishes_as_sigma_grows(imported):
    obs, eps = observation(), noise()
    qd = np.array([0.9, -0.6, 0.3, 0.0, 1.2, -0.3, 0.6])  # within DROID's +-3 rad/s
    command = Guidance(qd, 0.01, blender="direct")
    direct = imported.plan(ChunkRequest(obs, PROMPT, command, noise=eps))
    np.testing.assert_allclose(direct[:, :7], np.tile(qd, (15, 1)), atol=1e-5)
    unguided = imported.plan(ChunkRequest(obs, PROMPT, noise=eps))
    vague = imported.plan(ChunkRequest(obs, PROMPT, Guidance(qd, 1e12), noise=eps))
    np.testing.assert_allclose(vague, unguided, atol=1e-5)  # Sigma_u -> inf: no guidance
    sharp = imported.plan(ChunkRequest(obs, PROMPT, Guidance(qd, 1e-3), noise=eps))
    assert np.abs(sharp[:, :7] - qd).mean() < 0.5 * np.abs(unguided[:, :7] - qd).mean()


# ------------------------------------------------------------------ options and errors
def test_spec_options_override_the_checkpoints_action_space(folders):
    out = folders[2]
    with tiny_pi05_architecture():
        slow = make_policy(f"lerobot:{out}?speed=0.333", device="cpu")
        raw = make_policy(f"lerobot:{out}?action_space=joint_velocity", device="cpu")
    assert (slow.layout.action_space, slow.layout.speed) == ("droid", 0.333)
    assert (raw.layout.action_space, raw.layout.speed) == ("joint_velocity", 1.0)
    for bad, words in [
        ("?sped=0.5", "'sped'; use action_space, speed"),
        ("?action_space=cartesian", "unknown action space"),
        ("?speed=3", r"\(0, 1\]"),
        ("?speed=0.5&speed=0.4", "twice"),
    ]:
        with pytest.raises(ConfigError, match=words):
            make_policy(f"lerobot:{out}{bad}", device="cpu")


def test_import_errors_name_the_fix(folders, tmp_path):
    src, tok, _ = folders
    run = lambda s, **kw: import_openpi(s, tmp_path / "o", tokenizer=str(tok), **kw)  # noqa: E731
    with pytest.raises(MissingFileError, match="convert_jax_model_to_pytorch"):
        run(tmp_path / "nowhere")
    bare = tmp_path / "bare"
    bare.mkdir()
    with pytest.raises(MissingFileError, match=r"no model\.safetensors"):
        run(bare)
    (bare / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(MissingFileError, match=r"assets/droid/norm_stats\.json"):
        run(bare)
    shutil.copy(src / "assets" / "droid" / "norm_stats.json", bare / "norm_stats.json")
    with tiny_pi05_architecture(), pytest.raises(DataError, match="not a readable safetensors"):
        run(bare)
    stats = json.loads((bare / "norm_stats.json").read_text())
    del stats["norm_stats"]["actions"]["q99"]
    (bare / "norm_stats.json").write_text(json.dumps(stats))
    with pytest.raises(DataError, match="lacks q01/q99"):
        run(bare)
    with pytest.raises(ConfigError, match="speed factor"):
        run(src, speed=2.0)
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep.txt").write_text("x")
    with pytest.raises(ConfigError, match="--overwrite"):
        run(src)
    assert (tmp_path / "o" / "keep.txt").exists()  # nothing touched


def test_weights_of_the_wrong_shape_are_refused_before_anything_is_written(folders, tmp_path):
    """A pi05 whose chunk was 50 x 16 (a wrong action_dim in the converter's config) and the
    real 2B architecture (no tiny patch): the file does not fit, named, OUT not created."""
    src, tok, _ = folders
    wrong = tmp_path / "wrong"
    shutil.copytree(src, wrong)
    conf = json.loads((wrong / "config.json").read_text())
    (wrong / "config.json").write_text(json.dumps({**conf, "action_dim": 16}))
    with tiny_pi05_architecture(), pytest.raises(DataError, match=r"action_in_proj\.weight"):
        import_openpi(wrong, tmp_path / "o1", tokenizer=str(tok))
    with pytest.raises(DataError, match=r"does not fit LeRobot's pi0\.5"):
        import_openpi(src, tmp_path / "o2", tokenizer=str(tok))  # full-size pi0.5 expected
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_a_damaged_import_is_refused_at_load_instead_of_random_weights(folders, tmp_path):
    """LeRobot's own pi0.5 loader would print a warning and return random weights."""
    out = tmp_path / "damaged"
    shutil.copytree(folders[2], out)
    from safetensors.torch import load_file, save_file

    weights = load_file(out / "model.safetensors")
    weights.pop("action_out_proj.bias")
    save_file(weights, out / "model.safetensors")
    with tiny_pi05_architecture(), pytest.raises(ConfigError, match=r"missing model\.action_out"):
        make_policy(f"lerobot:{out}", device="cpu")


def test_the_import_defaults_to_the_paper_authors_speed(folders, tmp_path):
    """A third of DROID's scale (the authors' deployment): DROID's own 1.0 = 3 rad/s saturates
    the safety filter's caps at the Franka backend's default dynamics factor (docs/lerobot.md)."""
    from assistron.core.action_space import AUTHORS_SPEED

    src, tok, _ = folders
    with tiny_pi05_architecture():
        summary = import_openpi(src, tmp_path / "o", tokenizer=str(tok))
    assert summary["speed"] == AUTHORS_SPEED
    assert json.loads((tmp_path / "o" / "assistron.json").read_text())["speed"] == AUTHORS_SPEED
