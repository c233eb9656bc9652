"""Scripted-expert demonstrations are recorded as readable training episodes."""

from __future__ import annotations

import numpy as np

from assistron.policies.data import read_episodes
from assistron.policies.demos import record_expert_demos


def test_record_expert_demo_open_drawer(tmp_path):
    out = record_expert_demos(
        tmp_path / "demos", [1000], ("open_drawer",), progress=False, image_size=32
    )
    assert out["saved"] == {"open_drawer": 1}
    (ep,) = read_episodes(tmp_path / "demos")
    assert ep.task == "open the drawer" and ep.source_hw == (32, 32)
    assert ep.action.shape == (len(ep), 8) and ep.state.shape == (len(ep), 8)
    assert np.abs(ep.action[:, :7]).max() > 0.01  # the arm moves
    # frame k pairs the observation before step k with action k: the first state is the reset
    assert np.all(np.isfinite(ep.state)) and ep.images["exterior"].shape[1:] == (32, 32, 3)
