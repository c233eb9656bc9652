"""assistron.policies.batch: a batch of requests planned at once gives each request its own chunk
(to float rounding), on the shipped vision stand-in and the privileged-state prior, with the
mix a lockstep round holds (plain AUTO plans, guided ASSIST plans, real-time-chunking prefixes);
failures stay with the request that causes them."""

import numpy as np
import pytest
import torch

from assistron.assembly.system import load_policy
from assistron.core.interfaces import ChunkRequest, Guidance
from assistron.policies.batch import fusion_groups, plan_many, select_rows

# The batched float32 kernels round differently from a batch of one: measured on the AMD EPYC
# of this project at most 5e-7 rad/s (vision stand-in) and 3e-6 (state prior) on these
# requests; 1e-4 leaves room for other CPUs' kernels and still fails on any wrong row, noise
# or guidance (those move a chunk by 1e-2 and more).
TOL = 1e-4


def _observation(rng: np.random.Generator) -> dict:
    poses = np.concatenate(
        [rng.normal(0, 0.2, (5, 3)) + np.array([0.5, 0, 0.1]), np.tile([1, 0, 0, 0], (5, 1))], 1
    )
    return {
        "exterior_image": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
        "wrist_image": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
        "joint_position": (0.3 * rng.standard_normal(7)).astype(np.float32),
        "gripper_position": np.array([rng.random()], np.float32),
        "object_poses": poses.astype(np.float32),
    }


def _requests(seed: int = 0) -> list[ChunkRequest]:
    """Six requests: plain, guided, guided after a delay, with a prefix (plain and guided)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(6):
        guidance = Guidance(0.1 * rng.standard_normal(7), 0.005, start=i // 2) if i % 2 else None
        prefix = 0.1 * rng.standard_normal((10, 8)) if i in (2, 3) else None
        out.append(
            ChunkRequest(
                _observation(rng),
                ("open the drawer", "put the grape in the drawer")[i % 2],
                guidance,
                10,
                generator=torch.Generator().manual_seed(100 + i),
                prefix=prefix,
                inference_delay=2 if prefix is not None else 0,
            )
        )
    return out


def _alone(policy, requests: list[ChunkRequest]) -> list[np.ndarray]:
    """Each request planned by itself, from a fresh generator of the same seed."""
    from dataclasses import replace

    return [
        policy.plan(replace(r, generator=torch.Generator().manual_seed(100 + i)))
        for i, r in enumerate(requests)
    ]


@pytest.mark.parametrize("spec", [None, "state"], ids=["embedded", "state"])
def test_a_mixed_batch_plans_each_request_as_alone(spec):
    torch.set_num_threads(1)
    policy = load_policy(spec)
    requests = _requests()
    alone = _alone(policy, requests)
    together = policy.plan_batch(requests)
    assert len(together) == len(requests)
    for a, b in zip(alone, together, strict=True):
        assert b.shape == a.shape == (15, 8)
        assert np.abs(a - b).max() < TOL
    # the rows really are different requests (guidance and noise matter at this tolerance)
    assert np.abs(together[0] - together[1]).max() > 100 * TOL


def test_plain_rows_join_the_identity_posterior_group_and_other_blenders_stay_apart():
    policy = load_policy(None)
    requests = _requests()[:2]  # plain, posterior-guided
    assert fusion_groups(policy, requests) == [((("posterior", ()), 10), [0, 1])]
    from dataclasses import replace

    linear = replace(requests[1], guidance=replace(requests[1].guidance, blender="linear"))
    groups = fusion_groups(policy, [requests[0], linear])
    assert [rows for _, rows in groups] == [[0], [1]]
    assert groups[0][0] == (None, 10)


def test_a_request_that_fails_gets_its_own_exception_and_the_others_their_chunks():
    policy = load_policy(None)
    requests = _requests()[:3]
    broken = dict(requests[1].observation)
    broken["wrist_image"] = broken["wrist_image"][:100]  # not a frame this policy reads
    from dataclasses import replace

    answers = plan_many(
        policy, [requests[0], replace(requests[1], observation=broken), requests[2]]
    )
    assert isinstance(answers[1], ValueError) and "pixels" in str(answers[1])
    assert all(isinstance(a, np.ndarray) and a.shape == (15, 8) for a in (answers[0], answers[2]))


def test_select_rows_keeps_the_structure_of_the_features():
    policy = load_policy(None)
    obs = [r.observation for r in _requests()[:3]]
    features = policy.encode_batch(obs, ["open the drawer"] * 3)
    picked = select_rows(features, [2, 0])
    assert picked.batch == 2 and len(picked.keys) == len(features.keys)
    assert torch.equal(picked.cond[0], features.cond[2])
    assert torch.equal(picked.keys[1][1], features.keys[1][0])
    pair = select_rows((torch.arange(6).view(3, 2), torch.ones(3, 1, 2)), [1])
    assert pair[0].tolist() == [[2, 3]] and pair[1].shape == (1, 1, 2)
