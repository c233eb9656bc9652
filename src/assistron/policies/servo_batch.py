"""The paper-regime control's servo rollout for a batch of observations at once.

:meth:`PaperRegimePrior.mean_chunk <assistron.policies.paper_regime.PaperRegimePrior.mean_chunk>`
rolls the scripted expert's damped-least-squares servo out for one chunk: per step, the phase
logic picks a target, the differential IK turns it into joint velocities, the kinematic copy of
the scene moves on. For a batch (the lockstep worker's one policy call) each observation gets
its own kinematic copy (sharing one compiled model) and phase logic, and the IK of every row is
solved together: one batched Jacobian product, solve and pseudo-inverse per step
(:func:`dls_velocities`) instead of one small numpy call chain per row. The same arithmetic
as :meth:`assistron.sim.expert.DiffIK.velocity` row by row (numpy's batched LAPACK calls solve
each matrix as the single call does; ``tests/policies/test_paper_regime.py`` checks the chunks
against the solitary rollout).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["dls_velocities", "mean_chunks"]


def _pool(prior: Any, n: int) -> list[tuple[Any, Any]]:
    """``n`` (shadow, expert) pairs of ``prior`` (grown on demand, sharing the first model)."""
    from assistron.policies.paper_regime import _Shadow
    from assistron.sim.expert import Expert

    prior._ensure()
    pool = prior.__dict__.setdefault("_batch_pool", [(prior._shadow, prior._expert)])
    while len(pool) < n:
        shadow = _Shadow(prior._shadow.model)
        pool.append((shadow, Expert(shadow, prior.expert_config)))
    return pool[:n]


def mean_chunks(
    prior: Any, observations: Sequence[Mapping[str, Any]], prompts: Sequence[str]
) -> tuple[np.ndarray, list[bool]]:
    """The expert-like chunks (B, H, 8) in robot units of every observation, and whether each
    came near contact (its spread is then ``contact_spread``)."""
    from assistron.policies.paper_regime import CONTACT_PHASES, _Plan, subtask_for_prompt

    pool = _pool(prior, len(observations))
    plans = []
    for (sh, ex), obs, prompt in zip(pool, observations, prompts, strict=True):
        sh.sync(obs)
        g_meas = float(np.asarray(obs["gripper_position"]).reshape(-1)[0])
        plans.append(_Plan(prior, subtask_for_prompt(prompt or ""), g_meas, sh, ex))
    horizon = prior.layout.horizon
    out = np.zeros((len(plans), horizon, 8))
    contact = [False] * len(plans)
    dt = 1.0 / prior.layout.fps
    for k in range(horizon):
        steps = [plan.step(sh) for plan, (sh, _) in zip(plans, pool, strict=False)]
        moving = [i for i, st in enumerate(steps) if st[0] is not None]
        dq = np.zeros((len(plans), 7))
        if moving:
            ex = pool[0][1]
            dq[moving] = dls_velocities(
                ex.ik, [pool[i][1].ik for i in moving], [steps[i][:3] for i in moving]
            )
        for i, (plan, (sh, _)) in enumerate(zip(plans, pool, strict=False)):
            contact[i] |= plan.phase in CONTACT_PHASES
            out[i, k, :7], out[i, k, 7] = dq[i], steps[i][3]
            plan.advance(sh, dq[i], dt)
    return out, contact


def dls_velocities(ik: Any, iks: Sequence[Any], targets: Sequence[tuple]) -> np.ndarray:
    """:meth:`assistron.sim.expert.DiffIK.velocity` of every row at once: ``iks`` (one per row,
    on its own kinematic copy) toward ``targets`` ``(position, orientation, speed)``; ``ik``
    gives the gains and limits (the same config for all). Returns (B, 7) joint velocities."""
    from assistron.core.kinematics import rotation_error
    from assistron.sim import scene

    c, env = ik.cfg, ik.env
    tcp = [row.tcp() for row in iks]
    ep = np.stack([np.asarray(t[0], float) - p for t, (p, _) in zip(targets, tcp, strict=True)])
    er = np.stack([rotation_error(t[1], r) for t, (_, r) in zip(targets, tcp, strict=True)])
    speed = np.array([float(t[2]) for t in targets])
    v = _capped(c.pos_gain * ep, speed)
    w = _capped(c.rot_gain * er, np.full(len(targets), c.max_rot_speed))
    jac = np.stack([row.jacobian() for row in iks])  # (B, 6, 7)
    jjt = jac @ np.swapaxes(jac, 1, 2)
    jjt += np.eye(6) * c.damping**2
    twist = np.concatenate([v, w], axis=1)
    dq = (np.swapaxes(jac, 1, 2) @ np.linalg.solve(jjt, twist[..., None]))[..., 0]
    q = np.stack([row.env.data.qpos[row.qadr] for row in iks])
    lo, hi = env.q_low + c.limit_margin, env.q_high - c.limit_margin
    push = np.where(q < lo, lo - q, 0.0) + np.where(q > hi, hi - q, 0.0)
    qd = c.null_gain * (ik.posture - q) + 4.0 * push
    null = np.eye(7) - np.linalg.pinv(jac) @ jac
    dq += (null @ qd[..., None])[..., 0]
    scale = np.max(np.abs(dq) / (0.9 * scene.JOINT_VELOCITY_LIMITS), axis=1)
    over = scale > 1.0
    dq[over] /= scale[over, None]
    return dq


def _capped(x: np.ndarray, cap: np.ndarray) -> np.ndarray:
    """Rows of ``x`` scaled down to norm ``cap`` where longer (``DiffIK``'s speed caps)."""
    norm = np.linalg.norm(x, axis=1)
    over = norm > cap
    x = x.copy()
    x[over] *= (cap[over] / norm[over])[:, None]
    return x
