"""Cheap probes of the fusion at contact: where does a hand settle when a person pushes against
a prior that is confidently wrong there?

**Closed form**: with a Gaussian chunk prior (rung (d), ``policies.paper_regime``: per joint and
step std ``s``, any two steps correlated by ``rho``) and the person's command ``u`` repeated over
the chunk, :func:`fusion_gains` gives the gains ``alpha_c`` (the chunk's common part) and
``alpha_s`` (its within-chunk shape) by running the sampler's Euler steps on the mean, and
:func:`settle_kappa` the ``kappa`` of the hand's rest point ``d = kappa |u|`` past the prior's
wrong point. **Push test** (:func:`push_from`): from a frozen start state a :class:`PushUser`
holds a constant hand speed toward the true contact point through the real loop (ASSIST,
safety, physics); the rest point is measured along the push and compared with the closed form.
The derivation is in ``docs/decisions.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from assistron.core.guidance import DEFAULT_MAX_WEIGHT, posterior_variance
from assistron.core.interfaces import UserInput


@dataclass(frozen=True)
class Fusion:
    """One fusion setting of a probe: ``sigma_u`` (rad/s)^2 in physical units, ``jacobian``
    identity (the paper) or vjp, ``prior_std`` in the policy's normalized units (the VJP's
    ``r_t^2``; None: the paper's 1), ``max_weight`` (None: the method's default clamp)."""

    sigma_u: float
    jacobian: str = "identity"
    prior_std: float | None = None
    max_weight: float | None = None

    def blend_params(self) -> dict[str, Any]:
        out: dict[str, Any] = {"jacobian": self.jacobian}
        if self.prior_std is not None:
            out["prior_std"] = self.prior_std
        if self.max_weight is not None:
            out["max_weight"] = self.max_weight
        return out


def fusion_gains(
    fusion: Fusion,
    std: float,
    rho: float,
    horizon: int = 15,
    num_steps: int = 10,
    scale: float = 2.0,
) -> tuple[float, float]:
    """``(alpha_c, alpha_s)``: how far the expected guided chunk moves toward ``u`` on the
    prior's common and within-chunk directions (module docstring). ``std``: the prior's std
    per step in normalized units; ``scale``: the normalizer's gain (``Sigma_n = Sigma_u
    scale^2``; the control's joints are ``qd / 0.5``)."""
    sigma = fusion.sigma_u * scale * scale
    lam_c = std * std * (rho * horizon + 1.0 - rho)
    lam_s = std * std * (1.0 - rho)
    return tuple(_gain(fusion, lam, sigma, num_steps) for lam in (lam_c, lam_s))  # type: ignore[return-value]


def _gain(fusion: Fusion, lam: float, sigma: float, num_steps: int) -> float:
    """The mean of one eigencomponent after the sampler's Euler steps, with prior mean 0 and
    ``u = 1`` (so the guided mean is ``alpha``)."""
    vjp = fusion.jacobian == "vjp"
    clamp = fusion.max_weight
    if clamp is None:
        clamp = math.inf if vjp else DEFAULT_MAX_WEIGHT
    s_p = 1.0 if fusion.prior_std is None else fusion.prior_std
    x, dt = 0.0, 1.0 / num_steps
    for i in range(num_steps):
        t = i * dt
        k = (t * lam - (1.0 - t)) / (t * t * lam + (1.0 - t) ** 2)
        v = k * x  # the exact Gaussian velocity, prior mean 0
        if vjp and t == 0.0 and math.isinf(clamp):
            x += dt * v  # unguided first step (guidance.resolve_max_weight)
            continue
        w = min((1.0 - t) / t, clamp) if t > 0 else clamp
        x1 = x + (1.0 - t) * v
        jac = 1.0 + (1.0 - t) * k if vjp else 1.0
        x += dt * (v + w * jac * (1.0 - x1) / (posterior_variance(t, s_p) + sigma))
    return float(x)


def settle_kappa(
    alpha_c: float,
    alpha_s: float,
    gain: float = 4.0,
    dt: float = 1 / 15,
    horizon: int = 15,
    executed: int = 2,
) -> float:
    """Seconds of push per metre past the prior's point where the hand rests (module
    docstring): the servo's profile ``(1 - gain dt)^k``, its mean ``c`` over the chunk and
    ``e_x`` over the executed steps."""
    profile = (1.0 - gain * dt) ** np.arange(horizon)
    c, e_x = float(profile.mean()), float(profile[:executed].mean())
    return alpha_c / (gain * ((1.0 - alpha_c) * c + (1.0 - alpha_s) * (e_x - c)))


ARRIVED_M = 0.03
"""The prior has brought the hand to its contact point (its servo slows to a stop within a
few centimetres: at release it stops moving once within 1 cm sideways and 1 cm high)."""


REACHED_M = 0.005
"""The push reached the right contact point: its rest point within this of it along the push."""


class PushUser:
    """A person who holds the stick so the hand goes at ``speed`` m/s toward ``target`` (base
    frame), no rotation, no buttons (a :class:`~assistron.core.interfaces.UserInterface`)."""

    def __init__(self, env: Any, target: np.ndarray, speed: float) -> None:
        from assistron.sim.scene import TCP_SITE

        self.env, self.target, self.speed = env, np.asarray(target, float), float(speed)
        self.site = env.model.site(TCP_SITE).id

    def tcp(self) -> np.ndarray:
        return self.env.data.site_xpos[self.site].copy()

    def read(self, observation: Mapping[str, Any], now: float, mode: Any = None) -> UserInput:
        gap = self.target - self.tcp()
        norm = float(np.linalg.norm(gap))
        lin = np.zeros(3) if norm < 1e-4 else self.speed * gap / norm
        return UserInput(twist=np.concatenate([lin, np.zeros(3)]))


@dataclass(frozen=True)
class PushResult:
    """One push: the contact ``kind``, the prior's error ``error_m`` (wrong point to the right
    one), the hand's rest point along the push, ``past_m`` (metres past the wrong point toward
    the right one, the mean of the last second), whether it ``reached`` the right point
    (:data:`REACHED_M`), ``settle_s`` (when it came within 5 mm of its rest point for good) and
    ``kappa_s`` (``past_m / speed``; a lower bound of the fusion's kappa when it reached)."""

    key: str
    subtask: str
    kind: str
    speed: float
    error_m: float
    past_m: float
    reached: bool
    settle_s: float
    kappa_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def push_from(
    state: Any,
    fusion: Fusion,
    policy_spec: str,
    speed: float,
    seconds: float = 8.0,
    approach_s: float = 20.0,
) -> PushResult | None:
    """:class:`PushResult` of pushing at ``speed`` from start state ``state`` (a
    :class:`~assistron.experiments.start_states.StartState`) with ``fusion`` and the control
    prior ``policy_spec``. First the prior drives alone (the person idle, no detector, at most
    ``approach_s``) until the hand is within :data:`ARRIVED_M` of its own contact point, so
    that the push starts where the prior makes contact; then the person pushes for
    ``seconds``. Both points are re-read every tick (an object the fingers nudge moves them).
    None when the state has no contact ahead for that prior or the prior never got there."""
    system, user = _push_system(state, fusion, policy_spec, speed)
    try:
        loop, hz = system.loop, system.loop.config.control_hz
        prompt = loop.prompt
        loop.detector = None  # no handover: the prior alone takes the hand to its contact point
        user.speed = 0.0
        targets = None
        for _ in range(round(approach_s * hz)):
            targets = system.policy.contact_targets(loop.obs, prompt)
            if targets is None or loop.done:
                return None
            if float(np.linalg.norm(user.tcp() - targets[1])) < ARRIVED_M:
                break
            loop.step()
        else:
            return None
        kind, error = targets[0], float(np.linalg.norm(targets[2] - targets[1]))
        user.speed, path = speed, []
        for _ in range(round(seconds * hz)):
            targets = system.policy.contact_targets(loop.obs, prompt) or targets
            _, wrong, right = targets
            user.target = right
            loop.step()
            path.append(float((user.tcp() - wrong) @ (right - wrong)) / error)
            if loop.done:
                break
        return _push_result(state, kind, speed, error, path)
    finally:
        system.close()


def _push_system(state: Any, fusion: Fusion, policy_spec: str, speed: float):
    from dataclasses import replace

    from assistron.assembly.system import Models, build_system
    from assistron.experiments.harness import EpisodeSpec
    from assistron.experiments.start_states import start_in
    from assistron.sim.subtasks import get_subtask
    from assistron.users.profiles import profile

    spec = EpisodeSpec("assistron", profile("expert"), int(state.scene_seed))
    config = spec.system_config(Models(policy=policy_spec))
    loop = replace(config.loop, sigma_u_var=fusion.sigma_u, blend_params=fusion.blend_params())
    config = replace(config, loop=loop, time_limit_s=10_000.0)
    holder: dict[str, PushUser] = {}

    def make_user(robot: Any) -> PushUser:
        holder["user"] = PushUser(robot.env, np.zeros(3), speed)
        return holder["user"]

    system = build_system(config, make_user)
    system.loop.reset(seed=int(state.scene_seed))
    start_in(system.loop, state)
    system.loop.arbiter.prompt = get_subtask(state.subtask).prompt
    return system, holder["user"]


def _push_result(state: Any, kind: str, speed: float, error: float, path: list[float]):
    hz = 15.0
    rest = float(np.mean(path[-int(hz) :]))
    far = [i for i, x in enumerate(path) if abs(x - rest) > 0.005]
    return PushResult(
        key=state.key,
        subtask=state.subtask,
        kind=kind,
        speed=speed,
        error_m=round(error, 4),
        past_m=round(rest, 4),
        reached=bool(rest >= error - REACHED_M),
        settle_s=round((far[-1] + 1) / hz if far else 0.0, 3),
        kappa_s=round(rest / speed, 3),
    )
