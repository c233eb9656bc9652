"""assistron.experiments.render_check: rendering each camera at the size its consumers read (the
experiments' default) moves the policy's chunks and the detector's p_it on the frozen start
states by no more than the stated tolerances, and no detector decision flips."""

from assistron.assembly.system import load_detector, load_policy
from assistron.experiments.render_check import check_states, summarize
from assistron.experiments.start_states import load_dataset

# Tolerances, from benchmarks/results/render_fidelity.json (all 120 frozen states, render scale
# 2, this project's AMD EPYC): chunk difference median 0.0014 rad/s, max 0.055 rad/s (the
# chunk's own spread over noise is ~0.036 rad/s); |delta p_it| max 0.11; no decision flipped.
CHUNK_TOL = 0.1  # rad/s, any state
P_IT_TOL = 0.15


def test_consumer_sized_renders_agree_with_224_pixel_ones_on_the_start_states():
    states = load_dataset()[::20]  # 6 states across the sub-tasks
    sizes, checks = check_states(states, load_policy(None), load_detector(None), scale=2.0)
    assert sizes == {"exterior_image": 128, "wrist_image": 192}  # 2 x 64 (policy), 2 x 96
    summary = summarize(checks)
    assert summary["states"] == len(states) == 6
    assert summary["chunk_diff_rad_s"]["max"] < CHUNK_TOL
    assert summary["p_it_diff"]["max"] < P_IT_TOL
    assert summary["decisions_agree"] == len(states)
    assert all(c.chunk_diff > 0 for c in checks)  # the pixels do differ: not a vacuous check
