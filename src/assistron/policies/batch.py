"""Batched planning: many :class:`~assistron.core.interfaces.ChunkRequest` in one policy call.

The lockstep worker (:mod:`assistron.experiments.lockstep`) asks the policy once for every
episode that needs a chunk. :func:`plan_many` is that call for any backend: an in-process flow
policy (:class:`~assistron.policies.base.FlowChunkPolicy`) plans the whole batch at once
(:func:`plan_flow_batch`: one encoder pass, one denoising loop), any other backend plans the
requests one after another. Each request's answer is its own: the chunk, or the exception
planning it alone would raise. Per request the batched chunk is the solitary one up to float
rounding (``tests/policies/test_policy_batch.py`` bounds the difference; why:
``docs/decisions.md``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from assistron.core.interfaces import ChunkRequest

__all__ = [
    "fusion_groups",
    "observation_keys",
    "plan_flow_batch",
    "plan_many",
    "select_rows",
    "stack_observations",
]

Answer = np.ndarray | BaseException
"""What :func:`plan_many` returns per request: the chunk, or the exception it raised."""


def observation_keys(policy: Any) -> tuple[str, ...] | None:
    """The observation keys ``policy`` reads (its ``observation_keys``), None when it does not
    say (then every key is read)."""
    keys = getattr(policy, "observation_keys", None)
    return None if keys is None else tuple(keys)


def plan_many(policy: Any, requests: Sequence[ChunkRequest]) -> list[Answer]:
    """Every request's chunk (or the exception planning it raised), in order.

    A policy with ``plan_batch`` plans them together; if the batch raises, each request is
    planned alone, so a failure is attributed to the request that causes it (as in a solitary
    episode). Other policies plan them one by one."""
    batch = getattr(policy, "plan_batch", None)
    if batch is not None and len(requests) > 1:
        try:
            return list(batch(list(requests)))
        except Exception:  # find out which request fails: each gets its own answer
            pass
    answers: list[Answer] = []
    for request in requests:
        try:
            answers.append(policy.plan(request))
        except Exception as exc:  # handed to that episode's loop, which holds its arm
            answers.append(exc)
    return answers


def stack_observations(
    observations: Sequence[Mapping[str, Any]], keys: Sequence[str]
) -> dict[str, np.ndarray]:
    """One batch observation: ``keys`` of every observation stacked on a new first axis."""
    return {k: np.stack([np.asarray(o[k]) for o in observations]) for k in keys}


def select_rows(features: Any, index: Sequence[int]) -> Any:
    """The rows ``index`` of encoded features: a dataclass of tensors (or lists of tensors),
    a tuple of tensors, or a tensor."""
    idx = torch.as_tensor(list(index), dtype=torch.long)
    if isinstance(features, torch.Tensor):
        return features.index_select(0, idx)
    if isinstance(features, tuple):
        return tuple(select_rows(f, index) for f in features)
    if isinstance(features, list):
        return [select_rows(f, index) for f in features]
    if dataclasses.is_dataclass(features):
        values = {
            f.name: select_rows(getattr(features, f.name), index)
            for f in dataclasses.fields(features)
        }
        return type(features)(**values)
    raise TypeError(f"cannot select rows of {type(features).__name__} features")


def fusion_groups(policy: Any, requests: Sequence[ChunkRequest]) -> list[tuple[Any, list[int]]]:
    """Requests that one denoising loop can plan together: ``[(key, rows)]``.

    The key is ``None`` for plain (unguided) rows, else the blender's name and parameters;
    the Euler step count is part of it. Plain rows join a posterior group with the identity
    Jacobian (a row with ``Sigma_u = inf`` everywhere is exactly unguided there)."""
    keys: list[Any] = []
    for r in requests:
        if policy.normalized_guidance(r) is None:
            keys.append((None, r.num_steps))
        else:
            g = r.guidance
            keys.append(((g.blender, tuple(sorted((g.params or {}).items()))), r.num_steps))
    host = {steps: key for key, steps in keys if key is not None and _identity_posterior(key)}
    groups: dict[Any, list[int]] = {}
    for i, (key, steps) in enumerate(keys):
        if key is None and steps in host:
            key = host[steps]
        groups.setdefault((key, steps), []).append(i)
    return list(groups.items())


def _identity_posterior(key: tuple[str, tuple]) -> bool:
    name, params = key
    return name == "posterior" and dict(params).get("jacobian", "identity") == "identity"


def batch_noise(policy: Any, requests: Sequence[ChunkRequest]) -> torch.Tensor:
    """Each request's initial noise (its own, or drawn from its generator, in order), stacked."""
    return torch.stack(
        [
            r.noise if r.noise is not None else policy.sample_noise(generator=r.generator)
            for r in requests
        ]
    )


def plan_flow_batch(policy: Any, requests: Sequence[ChunkRequest]) -> list[np.ndarray]:
    """:meth:`FlowChunkPolicy.plan` for a batch: one ``encode_batch``, one denoising loop per
    :func:`fusion_groups` group (one, in an experiment), the chunks checked one by one."""
    from assistron.policies.base import check_actions, executed

    features = policy.encode_batch([r.observation for r in requests], [r.prompt for r in requests])
    noise = batch_noise(policy, requests)
    chunks = torch.empty_like(noise)
    for (key, steps), rows in fusion_groups(policy, requests):
        group = [requests[i] for i in rows]
        f = features if len(rows) == len(requests) else select_rows(features, rows)
        velocity = policy.with_prefix_batch(policy.velocity_fn(f), group)
        chunks[rows] = _denoise(policy, key, velocity, noise[rows], group, steps)
    actions = policy.unnormalize(chunks.detach()).cpu().numpy().astype(np.float64)
    return [check_actions(executed(a, policy.layout), policy.layout) for a in actions]


def _denoise(
    policy: Any, key: Any, velocity: Any, noise: torch.Tensor, group: list[ChunkRequest], steps
) -> torch.Tensor:
    from assistron.control.blenders import make_blender
    from assistron.core.flow import sample

    if key is None:
        with torch.no_grad():
            return sample(velocity, noise, steps)
    name, params = key
    lay = policy.layout
    us, sigmas = [], []
    for r in group:
        m = policy.normalized_guidance(r)
        if m is None:  # a plain row in a posterior group: not measured anywhere
            m = (torch.zeros(lay.horizon, lay.action_dim), torch.full_like(noise[0], float("inf")))
        us.append(m[0].to(noise))
        sigmas.append(m[1].to(noise))
    blender = make_blender(name, dict(params))
    return blender.fuse(velocity, noise, torch.stack(us), torch.stack(sigmas), steps)
