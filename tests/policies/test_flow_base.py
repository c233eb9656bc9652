"""assistron.policies.flow_base: the base both flow-matching policies share (the training step
loop both trainers run is tests/policies/training/test_step_loop.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from assistron.errors import ConfigError
from assistron.policies import flow_base
from assistron.policies.embedded import EmbeddedPolicy, EmbeddedPolicyConfig, tiny_config
from assistron.policies.embedded.model import ObsFeatures
from assistron.policies.state import StatePriorConfig, StatePriorPolicy, tiny_state_config
from assistron.policies.state.model import StateFeatures


def test_both_policies_are_flow_policies_with_their_own_formats():
    for cls in (EmbeddedPolicy, StatePriorPolicy):
        assert issubclass(cls, flow_base.FlowPolicy)
    assert EmbeddedPolicy.checkpoint_format == "assistron.policies.embedded"
    assert StatePriorPolicy.checkpoint_format == "assistron.policies.state"
    state = StatePriorPolicy(tiny_state_config()).checkpoint_dict()
    assert list(state)[:3] == ["format", "version", "privileged"] and state["privileged"]
    embedded = EmbeddedPolicy(tiny_config()).checkpoint_dict()
    assert "privileged" not in embedded
    assert embedded["action_layout"] == {
        "horizon": 15,
        "action_dim": 32,
        "executed_dims": 8,
        "fps": 15.0,
    }


def test_configs_round_trip_and_name_themselves_in_errors():
    cfg = tiny_config(cameras=("a", "b", "c"))
    d = cfg.to_dict()
    assert d["cameras"] == ["a", "b", "c"] and isinstance(d["vision_channels"], list)
    assert EmbeddedPolicyConfig.from_dict(d) == cfg
    state = tiny_state_config()
    assert StatePriorConfig.from_dict(state.to_dict()) == state
    with pytest.raises(ValueError, match="unknown policy config keys"):
        EmbeddedPolicyConfig.from_dict({**d, "colour": 1})
    with pytest.raises(ValueError, match="unknown state-prior config keys"):
        StatePriorConfig.from_dict({**state.to_dict(), "colour": 1})


def test_features_expand_one_observation_and_refuse_mismatched_batches():
    one = StateFeatures(torch.randn(1, 4))
    assert one.batch == 1 and one.expand(3).cond.shape == (3, 4)
    assert one.expand(1) is one
    obs = ObsFeatures([torch.zeros(1, 2, 5, 3)], [torch.zeros(1, 2, 5, 3)], torch.zeros(1, 6))
    wide = obs.expand(4)
    assert wide.keys[0].shape == (4, 2, 5, 3) and wide.cond.shape == (4, 6)
    with pytest.raises(ValueError, match="features of 2 observations cannot drive"):
        StateFeatures(torch.randn(2, 4)).expand(3)


def test_checkpoint_checks_name_the_problem():
    where = Path("x.pt")
    with pytest.raises(ConfigError, match="upgrade assistron"):
        flow_base.check_version(3, 2, where, "hint")
    with pytest.raises(ConfigError, match="invalid checkpoint version True"):
        flow_base.check_version(True, 2, where, "hint")
    weights = {"w": torch.zeros(10)}
    flow_base.check_weights(weights, 10, "x.pt", "hint", exact=True)
    flow_base.check_weights(weights, 1000, "x.pt", "hint", exact=False)  # within the margin
    with pytest.raises(ConfigError, match="describes a network of 11 parameters"):
        flow_base.check_weights(weights, 11, "x.pt", "hint", exact=True)
    with pytest.raises(ConfigError, match=r"weight 'w' is torch\.int64"):
        flow_base.check_weights({"w": torch.zeros(3, dtype=torch.long)}, 3, "x", "h", True)
    stats = {k: torch.zeros(2) for k in ("q01", "q99", "mean", "std")}
    flow_base.check_stats(stats, 2, "action_stats", "x.pt")
    with pytest.raises(ConfigError, match=r"shape \(3,\)"):
        flow_base.check_stats(stats, 3, "action_stats", "x.pt")
    with pytest.raises(ConfigError, match=r"config\.width = 0 must be an integer in 1\.\.8"):
        flow_base.check_config_values([("width", 0)], StatePriorConfig, {"width": 8}, "x", "h")
    with pytest.raises(ConfigError, match="positive finite"):
        flow_base.check_config_values([("mlp_ratio", float("nan"))], StatePriorConfig, {}, "x", "h")


def test_a_state_checkpoint_read_as_embedded_is_refused_by_name(tmp_path):
    path = StatePriorPolicy(tiny_state_config()).save(tmp_path / "state.pt")
    with pytest.raises(ConfigError, match="is not an embedded-policy checkpoint"):
        EmbeddedPolicy.read_checkpoint(path)
    assert not list(tmp_path.glob("*.tmp*"))  # the atomic write left no temporary file
