"""The fusion probes: the closed form of the rest point, checked against the real sampler, and
one push through the real loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assistron.core.guidance import guided_sample
from assistron.experiments.probes import (
    Fusion,
    PushUser,
    fusion_gains,
    push_from,
    settle_kappa,
)
from assistron.policies.paper_regime import gaussian_velocity


@pytest.mark.parametrize(
    ("sigma", "jacobian", "prior_std"),
    [(0.005, "identity", None), (5e-5, "identity", None), (0.005, "vjp", 0.06)],
)
def test_the_closed_form_gains_are_the_samplers_mean(sigma, jacobian, prior_std):
    """alpha_c from the Euler recursion on the mean equals the mean of real guided samples of
    a correlated Gaussian chunk prior (mean 0, u = 1 on every step)."""
    gen = torch.Generator().manual_seed(0)
    horizon, std, rho = 15, 0.06, 0.95
    velocity = gaussian_velocity(
        torch.zeros(horizon, 1, dtype=torch.float64),
        torch.full((1,), std, dtype=torch.float64),
        rho,
    )
    noise = torch.randn(20000, horizon, 1, dtype=torch.float64, generator=gen)
    u = torch.ones(horizon, 1, dtype=torch.float64)
    ps = 1.0 if prior_std is None else prior_std
    out = guided_sample(velocity, noise, u, sigma * 4, 10, jacobian, None, ps)
    alpha_c, _ = fusion_gains(Fusion(sigma, jacobian, prior_std), std, rho)
    assert float(out.mean()) == pytest.approx(alpha_c, abs=0.005)


def test_the_rest_point_grows_with_the_trust_in_the_person():
    gains = [fusion_gains(Fusion(s), 0.06, 0.95) for s in (5e-3, 5e-4, 5e-5)]
    kappas = [settle_kappa(*g) for g in gains]
    assert kappas == sorted(kappas) and kappas[0] > 0
    # no shape term (alpha_s = alpha_c = a): the servo's executed pull alone resists
    a, gain, dt = 0.5, 4.0, 1 / 15
    e_x = (1 + (1 - gain * dt)) / 2
    assert settle_kappa(a, a, gain, dt) == pytest.approx(a / (gain * (1 - a) * e_x))


def test_the_push_user_goes_at_its_speed_toward_its_target():
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    try:
        env.reset(seed=0)
        user = PushUser(env, np.zeros(3), 0.05)
        user.target = user.tcp() + np.array([0.0, 0.3, 0.4])
        twist = user.read({}, 0.0).twist
        np.testing.assert_allclose(twist[:3], [0.0, 0.03, 0.04])
        assert not np.any(twist[3:])
    finally:
        env.close()


def test_a_push_against_the_release_error_rests_between_the_two_points():
    from assistron.experiments.start_states import load_dataset

    state = next(s for s in load_dataset() if s.holding and s.phase == "insert")
    res = push_from(state, Fusion(0.005), "paper_regime", 0.05, seconds=4.0)
    assert res is not None and res.kind == "release" and res.error_m == pytest.approx(0.1)
    assert 0.0 < res.past_m < res.error_m and not res.reached  # the confident prior resists
    assert res.kappa_s == pytest.approx(res.past_m / 0.05)
