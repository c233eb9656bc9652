"""Flow-matching training on toy data: the loss goes down, runs resume, chunks are right."""

from __future__ import annotations

import json

import numpy as np
import torch

from assistron.policies.embedded import EmbeddedPolicy, tiny_config
from assistron.policies.training.data import ChunkDataset, action_chunks, synthetic_episodes
from assistron.policies.training.train import (
    TrainConfig,
    action_error,
    evaluate_loss,
    sample_time,
    train,
)


def test_sample_time_matches_pi0_distribution():
    t = sample_time(20000, (1.5, 1.0), torch.Generator().manual_seed(0))
    assert 0.0 <= float(t.min()) and float(t.max()) <= 0.999
    # s = 1 - t ~ Beta(1.5, 1) stretched to [0.001, 1]: mean 0.6 -> mean t ~ 0.4
    assert abs(float(t.mean()) - (1 - (0.001 + 0.999 * 0.6))) < 0.01


def test_action_chunks_hold_still_past_the_end():
    a = np.arange(4 * 8, dtype=np.float32).reshape(4, 8)
    c = action_chunks(a, 3)
    assert c.shape == (4, 3, 8)
    np.testing.assert_array_equal(c[0], a[:3])
    np.testing.assert_array_equal(c[3, 1:, :7], 0.0)  # velocities 0 beyond the end
    np.testing.assert_array_equal(c[3, 1:, 7], a[3, 7])  # gripper holds its last command


def test_training_reduces_loss_and_resumes(tmp_path, text_encoder):
    episodes = synthetic_episodes(6, 20, image_hw=(32, 32))
    cfg = tiny_config()
    tcfg = TrainConfig(
        steps=40,
        batch_size=32,
        lr=2e-3,
        warmup_steps=5,
        log_every=10,
        save_every=20,
        num_threads=1,
        val_fraction=0.0,
    )
    data = ChunkDataset(episodes, cfg, text_encoder.encode)
    torch.manual_seed(0)
    before = evaluate_loss(EmbeddedPolicy(cfg).model, data)
    summary = train(episodes, tmp_path, cfg, tcfg, resume=False, progress=False)
    after = summary["final_train_loss"]
    assert after < 0.8 * before, (before, after)
    lines = [json.loads(x) for x in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    assert lines[0]["event"] == "start" and lines[-1]["step"] == 40
    # resume: continues from step 40 to 50 with the stored optimizer state
    tcfg.steps = 50
    summary2 = train(episodes, tmp_path, cfg, tcfg, resume=True, progress=False)
    assert summary2["steps"] == 50
    policy = EmbeddedPolicy.load(tmp_path / "last.pt", text_encoder=text_encoder)
    assert policy.metadata["tasks"] == sorted({e.task for e in episodes})
    assert policy.processor.image_hw == (32, 32)
    ckpt = torch.load(tmp_path / "last.pt", weights_only=True)
    assert ckpt["train_state"]["step"] == 50
    err = action_error(policy.model, data, max_frames=64)
    assert err["frames"] == 64 and 0.0 <= err["gripper_agreement"] <= 1.0
    assert err["joint_velocity_mae_rad_s"] >= 0.0 and err["zero_action_mae_rad_s"] > 0.0
