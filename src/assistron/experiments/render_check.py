"""How much rendering each camera at the size its consumers read changes what they decide.

The experiments render each camera at the size its models read it (times
``SystemConfig.render_scale``; :func:`assistron.assembly.system.render_sizes`) instead of at 224
pixels with every consumer downsampling. The pixels differ (a 128-pixel render is not a 224-pixel
render downsampled), so the policy's chunks and the detector's ``p_it`` differ too. This module
measures by how much on the frozen start states (:mod:`assistron.experiments.start_states`):
per state, the policy's chunk from the same noise (max over steps and arm joints, rad/s) and
``p_it`` with the decision it feeds (``p_it > tau_it``), 224 pixels vs the consumer sizes.
``benchmarks/render_fidelity.py`` runs every state; ``tests/experiments/test_render_check.py``
a few, against the tolerances stated there.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["StateCheck", "check_states", "summarize"]

CAMERAS = {"exterior_image": "exterior", "wrist_image": "wrist"}


@dataclass(frozen=True)
class StateCheck:
    """One start state: ``chunk_diff`` (rad/s, max over the chunk's steps and the arm's joints
    between the chunk from 224-pixel frames and the one from the consumer sizes, same noise),
    ``spread`` (rad/s: the chunk's own spread over noise, mean std, for scale), ``p_full`` /
    ``p_consumer`` (the detector's ``p_it``) and whether the decision ``p_it > tau`` agrees."""

    key: str
    chunk_diff: float
    spread: float
    p_full: float
    p_consumer: float
    agree: bool


def _chunk(policy: Any, obs: Mapping[str, Any], prompt: str, seed: int) -> np.ndarray:
    import torch

    from assistron.core.interfaces import ChunkRequest

    request = ChunkRequest(obs, prompt, None, 10, generator=torch.Generator().manual_seed(seed))
    return policy.plan(request)[:, :7]


def _views(env: Any, sizes: Mapping[str, int]) -> dict[str, np.ndarray]:
    from assistron.sim import scene

    names = {"exterior": scene.EXTERIOR_CAMERA, "wrist": scene.WRIST_CAMERA}
    return {k: env.render_camera(names[CAMERAS[k]], n, n) for k, n in sizes.items()}


def check_state(
    env: Any, state: Any, policy: Any, detector: Any, sizes: Mapping[str, int], tau: float
) -> StateCheck:
    """:class:`StateCheck` of one start state (``env`` is put in it)."""
    from assistron.experiments.start_states import restore
    from assistron.sim.subtasks import get_subtask

    full = {k: np.array(v) for k, v in restore(env, state).items()}
    prompt = get_subtask(state.subtask).prompt
    consumer = {**full, **_views(env, sizes)}
    ref = _chunk(policy, full, prompt, 0)
    diff = float(np.abs(_chunk(policy, consumer, prompt, 0) - ref).max())
    spread = float(np.std([_chunk(policy, full, prompt, s) for s in (1, 2, 3, 4)], axis=0).mean())
    opened = state.gripper < 0.5
    p0 = float(detector.predict(full["wrist_image"], opened))
    p1 = float(detector.predict(consumer["wrist_image"], opened))
    return StateCheck(state.key, diff, spread, p0, p1, (p0 > tau) == (p1 > tau))


def check_states(
    states: Sequence[Any], policy: Any, detector: Any, scale: float = 2.0, tau: float = 0.5
) -> tuple[dict[str, int], list[StateCheck]]:
    """The consumer sizes at ``scale`` and the :class:`StateCheck` of every state."""
    from assistron.assembly.system import render_sizes
    from assistron.experiments.start_states import scoring_env

    sizes = render_sizes([policy, detector], 224, scale)
    env = scoring_env(render=True)
    try:
        return sizes, [check_state(env, s, policy, detector, sizes, tau) for s in states]
    finally:
        env.close()


def summarize(checks: Sequence[StateCheck]) -> dict[str, Any]:
    """Median, 90th percentile and max of the chunk and ``p_it`` differences, the share of
    agreeing decisions, and the chunks' own spread (for scale)."""
    diff = np.array([c.chunk_diff for c in checks])
    dp = np.array([abs(c.p_consumer - c.p_full) for c in checks])

    def stats(x: np.ndarray) -> dict[str, float]:
        return {
            "median": float(np.median(x)),
            "p90": float(np.percentile(x, 90)),
            "max": float(x.max()),
        }

    return {
        "states": len(checks),
        "chunk_diff_rad_s": stats(diff),
        "chunk_spread_rad_s_mean": float(np.mean([c.spread for c in checks])),
        "p_it_diff": stats(dp),
        "decisions_agree": int(sum(c.agree for c in checks)),
        "per_state": [asdict(c) for c in checks],
    }
