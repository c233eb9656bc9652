"""assistron.policies.training.state: the privileged-state prior's demonstrations (held-out
seeds refused, frames as the env gives them, resumable) and a smoke training that lowers the
loss."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import assistron.sim
from assistron.policies.state import StatePriorPolicy, tiny_state_config
from assistron.policies.training.state.demos import (
    check_training_seeds,
    read_state_demos,
    record_state_demos,
    seed_file,
)
from assistron.policies.training.state.train import (
    StateChunkDataset,
    StateTrainConfig,
    evaluate_loss,
    train_state_prior,
)
from assistron.sim.env import EnvConfig

PROMPT = "open the drawer"


@pytest.fixture(scope="module")
def env():
    e = gym.make(
        assistron.sim.ENV_ID, config=EnvConfig(render_exterior=False, render_wrist=False)
    ).unwrapped
    yield e
    e.close()


def test_recorder_refuses_held_out_seeds(tmp_path):
    for seed in (0, 19, 100, 116, 200, 216):
        with pytest.raises(ValueError, match="held out"):
            check_training_seeds([3000, seed])
    assert check_training_seeds(range(1000, 1003)) == [1000, 1001, 1002]
    with pytest.raises(ValueError, match="held out"):
        record_state_demos(tmp_path, [7])


def test_recording_and_smoke_training_lower_the_loss(text_encoder, env, tmp_path):
    summary = record_state_demos(tmp_path / "demos", [3001], subtasks=("open_drawer",))
    assert summary["saved"] == {"open_drawer": 1} and summary["frames"] > 50
    episodes = read_state_demos(tmp_path / "demos")
    (ep,) = episodes
    assert (ep.subtask, ep.prompt, ep.seed) == ("open_drawer", PROMPT, 3001)
    obs0, _ = env.reset(seed=3001)  # frame 0 is the observation of the reset scene
    np.testing.assert_array_equal(ep.object_poses[0], obs0["object_poses"])
    np.testing.assert_array_equal(ep.state[0, :7], obs0["joint_position"])
    assert np.abs(ep.action[:, :7]).max() > 0.05 and ep.action[:, 7].max() == 1.0
    again = record_state_demos(tmp_path / "demos", [3001], subtasks=("open_drawer",))
    assert again["skipped_existing"] == 1 and seed_file(tmp_path / "demos", 3001).is_file()

    cfg = tiny_state_config(width=64)
    tcfg = StateTrainConfig(
        steps=150,
        batch_size=32,
        lr=3e-3,
        warmup_steps=10,
        log_every=50,
        val_every=10**9,
        save_every=10**9,
        val_fraction=0.0,
    )
    torch.manual_seed(tcfg.seed)  # the initialisation train_state_prior starts from
    start = StatePriorPolicy(cfg, text_encoder=text_encoder)
    data = StateChunkDataset(episodes, cfg, start.embed_prompts)
    initial = evaluate_loss(start.model, data)
    out = train_state_prior(episodes, tmp_path / "run", cfg, tcfg, text_encoder=text_encoder)
    assert out["steps"] == 150 and out["train_frames"] == len(ep)
    assert out["final_train_loss"] < 0.6 * initial, (initial, out["final_train_loss"])
    log = (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()
    assert len(log) >= 4  # start record + logged steps
    trained = StatePriorPolicy.load(tmp_path / "run" / "last.pt", text_encoder=text_encoder)
    assert trained.metadata["train_seeds"] == [3001]
