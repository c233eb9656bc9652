"""assistron.core.flow: time conventions, Euler sampler, openpi/LeRobot converters."""

import pytest
import torch

from assistron.core import flow
from assistron.core.priors import gaussian_prior


def linear_field(a_t: torch.Tensor, t: float) -> torch.Tensor:
    """A time-dependent field, so a wrong time mapping would show."""
    return -a_t * (1.0 + t) + torch.sin(torch.as_tensor(3.0 * t))


def test_euler_matches_hand_written_loop():
    noise = torch.randn(5, 3, generator=torch.Generator().manual_seed(0))
    a = noise.clone()
    for i in range(4):
        a = a + 0.25 * linear_field(a, i / 4)
    assert torch.equal(flow.sample(linear_field, noise, num_steps=4), a)


@pytest.mark.parametrize("num_steps", [4, 8, 10, 32])
def test_openpi_convention_gives_identical_samples(num_steps):
    noise = torch.randn(16, 15, 8, generator=torch.Generator().manual_seed(1))
    ours = flow.sample(linear_field, noise, num_steps)
    theirs = flow.sample_openpi(flow.velocity_to_openpi(linear_field), noise, num_steps)
    # t -> s = 1 - t -> t round-trips exactly on dyadic grids; within 1 ulp-scale otherwise
    if num_steps in (4, 8, 32):
        assert torch.equal(ours, theirs)
    else:
        assert torch.allclose(ours, theirs, atol=1e-6, rtol=0)


def test_velocity_from_openpi_flips_sign_and_time():
    v_theirs = flow.velocity_to_openpi(linear_field)
    a = torch.randn(3, 2)
    assert torch.allclose(v_theirs(a, 0.25), -linear_field(a, 0.75))
    back = flow.velocity_from_openpi(v_theirs)
    assert torch.allclose(back(a, 0.3), linear_field(a, 0.3))
    assert flow.to_openpi_time(0.0) == 1.0 and flow.from_openpi_time(1.0) == 0.0


def test_exact_gaussian_field_reproduces_the_prior():
    prior = gaussian_prior(mean=torch.tensor([1.0, -2.0]), std=torch.tensor([0.5, 1.5]), shape=(2,))
    noise = torch.randn(20000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    x = flow.sample(prior.velocity, noise, num_steps=200)
    assert torch.allclose(x.mean(0), prior.mean(), atol=0.03)
    assert torch.allclose(x.std(0), prior.std(), rtol=0.03)


def test_one_step_estimate_is_exact_on_the_straight_path():
    a1, eps = torch.randn(4, 3), torch.randn(4, 3)
    a_t, v = flow.conditional_path(a1, eps, 0.3)
    assert torch.allclose(flow.one_step_estimate(a_t, v, 0.3), a1, atol=1e-6)


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan")])
def test_time_outside_unit_interval_is_rejected(bad):
    with pytest.raises(ValueError, match="t_start"):
        flow.sample(linear_field, torch.zeros(2), num_steps=2, t_start=bad)


def test_bad_step_count_is_rejected():
    with pytest.raises(ValueError, match="num_steps"):
        flow.sample(linear_field, torch.zeros(2), num_steps=0)
