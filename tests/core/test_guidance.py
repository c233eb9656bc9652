"""assistron.core.guidance: Eq. (guidance3) against the formula and against closed-form
posteriors."""

import math

import pytest
import torch

from assistron.control.blenders.diffusion import diffusion_assist
from assistron.control.blenders.linear import linear_blend
from assistron.core import flow, guidance
from assistron.core.priors import bimodal_prior, gaussian_prior, smooth_chunk_prior

GEN = torch.Generator().manual_seed(0)


def reference_guidance(a1_hat, u, t, sigma_u):
    """Eq. (guidance3) written out literally, with no clamp."""
    r2 = (1 - t) ** 2 / ((1 - t) ** 2 + t**2)
    return ((1 - t) / t) * (u - a1_hat) / (r2 + sigma_u)


@pytest.mark.parametrize("t", [0.05, 0.1, 1 / 6, 0.3, 0.5, 0.9, 0.999])
def test_clamp_is_the_only_deviation_from_the_formula(t):
    a1_hat, u = torch.randn(15, 32, generator=GEN), torch.randn(15, 32, generator=GEN)
    sigma = torch.rand(15, 32, generator=GEN)
    max_weight = 5.0
    got = guidance.posterior_guidance(a1_hat, u, t, sigma, max_weight=max_weight)
    ref = reference_guidance(a1_hat, u, t, sigma)
    w = (1 - t) / t
    if w <= max_weight:
        assert torch.allclose(got, ref, rtol=1e-6, atol=1e-7)
    else:  # the bound replaces (1-t)/t by max_weight and changes nothing else
        assert torch.allclose(got, ref * (max_weight / w), rtol=1e-6, atol=1e-7)
    unclamped = guidance.posterior_guidance(a1_hat, u, t, sigma, max_weight=math.inf)
    assert torch.allclose(unclamped, ref, rtol=1e-6, atol=1e-7)


def test_infinite_sigma_means_not_measured_and_exactly_zero():
    a1_hat, u = torch.randn(15, 32, generator=GEN), torch.randn(15, 32, generator=GEN)
    sigma = guidance.chunk_sigma_u(15, 32, 0.1, measured_dims=7)
    g = guidance.posterior_guidance(a1_hat, u, 0.4, sigma)
    assert torch.all(g[:, 7:] == 0) and torch.all(g[:, :7] != 0)
    assert torch.all(guidance.posterior_guidance(a1_hat, u, 0.4, math.inf) == 0)


def test_weight_vanishes_at_t_one_and_needs_a_clamp_at_t_zero():
    a1_hat, u = torch.zeros(3), torch.ones(3)
    assert torch.all(guidance.posterior_guidance(a1_hat, u, 1.0, 0.0) == 0)
    assert torch.allclose(
        guidance.posterior_guidance(a1_hat, u, 0.0, 0.0, max_weight=5.0), torch.full((3,), 5.0)
    )
    with pytest.raises(ValueError, match="max_weight"):
        guidance.posterior_guidance(a1_hat, u, 0.0, 0.0, max_weight=math.inf)


def test_prior_std_sets_the_posterior_variance_of_a_gaussian():
    s, t = 0.4, 0.3
    assert guidance.posterior_variance(t, 1.0) == pytest.approx((0.7**2) / (0.7**2 + 0.09))
    # exact Var[a1 | a_t] for a1 ~ N(0, s^2), a_t = t a1 + (1-t) eps
    exact = 1.0 / (1.0 / s**2 + t**2 / (1 - t) ** 2)
    assert guidance.posterior_variance(t, s) == pytest.approx(exact)


def unguided_reference(prior, noise, steps):
    return flow.sample(prior.velocity, noise, num_steps=steps)


@pytest.mark.parametrize("jacobian", ["identity", "vjp"])
def test_sigma_inf_reproduces_the_unguided_sample_bit_for_bit(jacobian):
    prior = bimodal_prior()
    noise = torch.randn(256, 2, dtype=torch.float64, generator=GEN)
    base = unguided_reference(prior, noise, 10)
    got = guidance.guided_sample(prior.velocity, noise, torch.ones(2), math.inf, 10, jacobian)
    assert torch.equal(got, base)


@pytest.mark.parametrize("jacobian", ["identity", "vjp"])
def test_tiny_sigma_drives_samples_to_u(jacobian):
    prior = gaussian_prior(0.0, 1.0, shape=(15, 8))
    noise = torch.randn(64, 15, 8, dtype=torch.float64, generator=GEN)
    u = torch.full((15, 8), 0.7, dtype=torch.float64)
    x = guidance.guided_sample(prior.velocity, noise, u, 1e-6, num_steps=50, jacobian=jacobian)
    assert (x - u).abs().max() < 0.02


def gaussian_case():
    prior = gaussian_prior(mean=torch.tensor([1.0, -0.5]), std=torch.tensor([0.5, 2.0]), shape=(2,))
    u = torch.tensor([2.0, 1.0], dtype=torch.float64)
    sigma = torch.tensor([0.25, 0.5], dtype=torch.float64)
    return prior, u, sigma, prior.posterior(u, sigma)


def fidelity(x, post):
    """(|mean error| / posterior std, std ratio), per dimension."""
    return ((x.mean(0) - post.mean()) / post.std()).abs(), x.std(0) / post.std()


def test_vjp_with_the_right_prior_std_converges_to_the_exact_posterior():
    prior, u, sigma, post = gaussian_case()
    noise = torch.randn(20000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    errors = []
    for steps in (10, 50, 200):
        x = guidance.guided_sample(
            prior.velocity,
            noise,
            u,
            sigma,
            steps,
            jacobian="vjp",
            prior_std=torch.tensor([0.5, 2.0], dtype=torch.float64),
        )
        err, ratio = fidelity(x, post)
        errors.append(err.max().item() + (ratio - 1).abs().max().item())
    # measured (seed 3): 10 steps 0.27, 50 steps 0.06, 200 steps 0.02
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.06
    err, ratio = fidelity(x, post)
    assert err.max() < 0.05 and (ratio - 1).abs().max() < 0.03


def test_identity_mismatch_follows_the_prior_scale():
    """The identity version assumes a unit-variance prior and J = I.

    Where the prior is narrower than 1 (dim 0, std 0.5 -- the usual case for a VLA's
    observation-conditioned chunk in normalized space) it pulls harder toward u than the exact
    posterior and shrinks the spread; where it is wider (dim 1, std 2) it pulls less.
    """
    prior, u, sigma, post = gaussian_case()
    noise = torch.randn(20000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    x = guidance.guided_sample(prior.velocity, noise, u, sigma, 200)
    dist_guided = (x.mean(0) - u).abs()
    dist_exact = (post.mean() - u).abs()
    # measured: dim 0 mean 1.94 vs exact 1.50 (u = 2); dim 1 mean 0.67 vs exact 0.83 (u = 1)
    assert dist_guided[0] < 0.5 * dist_exact[0]
    assert dist_guided[1] > 1.5 * dist_exact[1]
    assert x.std(0)[0] < 0.95 * post.std()[0]


def in_mode(x, sign):
    return (sign * x[:, 0] > 1.0).double().mean().item()


def between(x):
    return (x[:, 0].abs() < 1.0).double().mean().item()


@pytest.mark.parametrize("jacobian", ["identity", "vjp"])
def test_bimodal_posterior_keeps_the_users_mode_linear_blend_lands_between(jacobian):
    prior = bimodal_prior(separation=2.0, std=0.35)
    noise = torch.randn(4000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    u = torch.tensor([1.6, 0.3], dtype=torch.float64)  # near the right-hand mode
    post = guidance.guided_sample(
        prior.velocity,
        noise,
        u,
        0.5,
        10,
        jacobian=jacobian,
        prior_std=0.35 if jacobian == "vjp" else 1.0,
    )
    vla = flow.sample(prior.velocity, noise, 10)
    lin = linear_blend(vla, u, alpha=0.5)
    # measured: guidance 100% in the mode; linear blending ~50% between the modes
    assert in_mode(post, +1) >= 0.9
    assert between(post) < 0.05
    assert between(lin) > 0.4


def jerk_rms(x, dims=2, hz=15.0):
    d3 = torch.diff(x[..., :dims], n=3, dim=-2) * hz**3
    return d3.pow(2).mean(dim=(-1, -2)).sqrt()


def test_diffusion_assist_with_noise_filled_latents_is_rougher_than_posterior():
    prior = smooth_chunk_prior(horizon=15, executed_dims=2, latent_dims=2)
    horizon, dims = prior.shape
    noise = torch.randn(
        1000, horizon, dims, dtype=torch.float64, generator=torch.Generator().manual_seed(5)
    )
    target = prior.sample(1, generator=torch.Generator().manual_seed(6))[0]
    u = torch.zeros(horizon, dims, dtype=torch.float64)
    u[:, :2] = target[0, :2]  # one joystick reading repeated over H, as in the paper
    sigma = guidance.chunk_sigma_u(horizon, dims, 0.05, measured_dims=2)
    commanded = torch.isfinite(sigma)
    posterior = guidance.guided_sample(prior.velocity, noise, u, sigma, 10)
    diffusion = diffusion_assist(prior.velocity, noise, u, gamma=0.3, mask=commanded)
    # measured: median jerk 54 (posterior) vs 146 (diffusion assistance)
    assert jerk_rms(diffusion).median() > 1.5 * jerk_rms(posterior).median()


@pytest.mark.parametrize(
    ("u_shape", "sigma", "match"),
    [((15, 31), 0.1, "u has shape"), ((15, 32), torch.ones(14, 32), "sigma_u has shape")],
)
def test_shape_mismatch_names_the_argument(u_shape, sigma, match):
    with pytest.raises(ValueError, match=match):
        guidance.posterior_guidance(torch.zeros(15, 32), torch.zeros(u_shape), 0.5, sigma)


@pytest.mark.parametrize("sigma", [-0.1, float("nan")])
def test_bad_sigma_is_rejected(sigma):
    with pytest.raises(ValueError, match="sigma_u"):
        guidance.posterior_guidance(torch.zeros(3), torch.zeros(3), 0.5, sigma)


def test_nan_in_u_is_rejected_everywhere():
    u = torch.tensor([0.0, float("nan"), 0.0])
    with pytest.raises(ValueError, match="u contains NaN"):
        guidance.posterior_guidance(torch.zeros(3), u, 0.5, 0.1)
    with pytest.raises(ValueError, match="u contains NaN"):
        guidance.guided_sample(lambda a, t: -a, torch.zeros(3), u, 0.1)


@pytest.mark.parametrize("t", [-0.01, 1.01])
def test_time_outside_unit_interval_is_rejected(t):
    with pytest.raises(ValueError, match="t must lie"):
        guidance.posterior_guidance(torch.zeros(3), torch.zeros(3), t, 0.1)


def test_unknown_jacobian_is_rejected():
    with pytest.raises(ValueError, match="jacobian"):
        guidance.guided_velocity(lambda a, t: a, torch.zeros(2), 0.1, jacobian="exact")


def test_batch_of_chunks_shares_one_measurement():
    a1_hat = torch.randn(4, 15, 8, generator=GEN)
    u = torch.randn(15, 8, generator=GEN)
    g = guidance.posterior_guidance(a1_hat, u, 0.5, 0.2)
    assert torch.allclose(g[2], guidance.posterior_guidance(a1_hat[2], u, 0.5, 0.2))


def test_vjp_equals_identity_when_the_jacobian_is_the_identity():
    # v(a, t) = c - a / (1 - t)  ->  a1_hat = a + (1-t) v = (1-t) c: J = 0 -> no guidance
    # v(a, t) = c  -> a1_hat = a + (1-t) c: J = I -> identity and vjp agree exactly
    c = torch.tensor([0.3, -0.2])
    u, noise = torch.tensor([1.0, 1.0]), torch.randn(8, 2, generator=GEN)
    ident = guidance.guided_sample(
        lambda a, t: c.expand_as(a), noise, u, 0.1, 10, "identity", max_weight=5.0
    )
    vjp = guidance.guided_sample(
        lambda a, t: c.expand_as(a), noise, u, 0.1, 10, "vjp", max_weight=5.0
    )
    assert torch.allclose(ident, vjp, atol=1e-6)


def test_chunk_sigma_u_layout():
    sigma = guidance.chunk_sigma_u(15, 32, torch.arange(7.0) + 1, measured_dims=7, measured_steps=5)
    assert sigma.shape == (15, 32)
    assert torch.equal(sigma[0, :7], torch.arange(7.0) + 1)
    assert torch.isinf(sigma[5:]).all() and torch.isinf(sigma[:, 7:]).all()
    with pytest.raises(ValueError, match="variance"):
        guidance.chunk_sigma_u(15, 32, -1.0)


# --------------------------------------------------------------------------- RTC's prefix


def _lerobot_rtc(execution_horizon: int, max_weight: float = 10.0):
    from lerobot.configs import RTCAttentionSchedule
    from lerobot.policies.rtc.configuration_rtc import RTCConfig
    from lerobot.policies.rtc.modeling_rtc import RTCProcessor

    cfg = RTCConfig(
        enabled=True,
        mode="guided",
        execution_horizon=execution_horizon,
        max_guidance_weight=max_weight,
        prefix_attention_schedule=RTCAttentionSchedule.LINEAR,
    )
    return RTCProcessor(cfg)


@pytest.mark.parametrize("delay, horizon_exec", [(0, 10), (3, 10), (5, 8), (12, 10), (2, 15)])
def test_prefix_weights_are_lerobots_linear_schedule(delay, horizon_exec):
    from assistron.core.guidance import prefix_weights

    rtc = _lerobot_rtc(horizon_exec)
    want = rtc.get_prefix_weights(delay, horizon_exec, 15)
    torch.testing.assert_close(prefix_weights(delay, horizon_exec, 15), want)


def test_prefix_guidance_is_lerobots_rtc_denoise_step_in_the_papers_time():
    """One Euler velocity of our prefix guidance equals LeRobot's RTCProcessor.denoise_step on
    the same network, converted with assistron.core.flow (their time s = 1 - t, v_theirs = -v)."""
    from assistron.core.flow import velocity_to_openpi
    from assistron.core.guidance import prefix_guided_velocity, prefix_weights

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(32, 64), torch.nn.Tanh(), torch.nn.Linear(64, 32))

    def v_paper(a, t):  # any velocity field, differentiable in a
        return net(a) * (1 + t)

    prefix = torch.randn(15, 32)
    delay, h_exec = 4, 10
    rtc = _lerobot_rtc(h_exec)
    theirs = velocity_to_openpi(v_paper)
    ours = prefix_guided_velocity(
        v_paper, prefix, prefix_weights(delay, h_exec, 15)[:, None].expand(15, 32).clone()
    )
    for t in (0.0, 0.3, 0.7, 0.9):
        x = torch.randn(15, 32)
        s = 1.0 - t
        want = rtc.denoise_step(x, prefix[:10], delay, s, lambda xx, s=s: theirs(xx, s), h_exec)
        torch.testing.assert_close(ours(x, t), -want, rtol=1e-5, atol=1e-5)


def test_the_prefix_is_inpainted_into_a_gaussian_prior_s_chunk():
    """With a Gaussian chunk prior (exact velocity field) the frozen steps come out within 0.05
    of the prefix (1.5 prior stds away), the unconstrained tail stays the prior's."""
    from assistron.core.flow import sample
    from assistron.core.guidance import prefix_guided_velocity, prefix_weights
    from assistron.core.priors import gaussian_prior

    mean, std = 0.0, 0.5
    prior = gaussian_prior(mean, std, shape=(15, 8))
    prefix = torch.full((15, 8), 0.75)
    weights = prefix_weights(4, 10, 15)[:, None].expand(15, 8).clone()
    field = prefix_guided_velocity(prior.velocity, prefix, weights)
    torch.manual_seed(1)
    chunks = torch.stack([sample(field, torch.randn(15, 8), num_steps=10) for _ in range(200)])
    assert (chunks[:, :4].mean(0) - 0.75).abs().max() < 0.05  # the frozen prefix
    assert chunks[:, 12:].mean().abs() < 0.1  # past the execution horizon: the prior


def test_no_prefix_and_no_measurement_leave_the_chunk_bit_identical():
    from assistron.core.flow import sample
    from assistron.core.guidance import guided_sample, prefix_guided_velocity

    net = torch.nn.Linear(8, 8)
    field = lambda a, t: net(a)  # noqa: E731
    noise = torch.randn(15, 8)
    plain = sample(field, noise, num_steps=10)
    zero_w = prefix_guided_velocity(field, torch.ones(15, 8), torch.zeros(15, 8))
    assert torch.equal(sample(zero_w, noise, num_steps=10), plain)
    assert torch.equal(guided_sample(field, noise, torch.zeros(15, 8), math.inf), plain)
