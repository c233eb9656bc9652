"""The joystick measurement u and Sigma_u: shapes, infs, normalization, idle."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assistron.core.measurement import AffineNormalizer, is_idle, user_measurement

QD = np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1, 0.2])


def test_shapes_and_unmeasured_dims() -> None:
    out = user_measurement(QD, horizon=15, action_dim=32, sigma_u_var=0.04)
    assert out is not None
    u, sig = out
    assert u.shape == sig.shape == (15, 32) and u.dtype == torch.float32
    torch.testing.assert_close(u[:, :7], torch.tensor(QD, dtype=torch.float32).expand(15, 7))
    torch.testing.assert_close(sig[:, :7], torch.full((15, 7), 0.04))
    assert torch.all(torch.isinf(sig[:, 7:])) and torch.all(sig[:, 7:] > 0)  # gripper + padding
    assert torch.all(u[:, 7:] == 0) and torch.all(torch.isfinite(u))
    assert torch.equal(u[0], u[-1])  # repeated over the horizon


def test_guidance_is_exactly_zero_where_unmeasured() -> None:
    u, sig = user_measurement(QD, sigma_u_var=0.04)  # type: ignore[misc]
    a1_hat = torch.randn(15, 32)
    r2 = 0.3
    g = (u - a1_hat) / (r2 + sig)  # the residual of the paper's guidance (Eq. guidance4)
    assert torch.all(g[:, 7:] == 0) and not torch.any(torch.isnan(g))
    assert torch.all(g[:, :7] != 0)


def test_quantile_normalization_and_scaled_variance() -> None:
    q01 = np.array([-1.0, -2.0, -0.5, -1.0, -1.0, -1.0, -1.0, 0.0])
    q99 = np.array([1.0, 2.0, 1.5, 1.0, 3.0, 1.0, 1.0, 1.0])
    norm = AffineNormalizer.from_quantiles(q01, q99)
    torch.testing.assert_close(
        norm.normalize(torch.tensor(q01)), -torch.ones(8, dtype=torch.float64)
    )
    torch.testing.assert_close(
        norm.normalize(torch.tensor(q99)), torch.ones(8, dtype=torch.float64)
    )
    var = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07])
    u, sig = user_measurement(QD, normalizer=norm, sigma_u_var=var, dtype=torch.float64)  # type: ignore[misc]
    mid, half = (q01 + q99) / 2, (q99 - q01) / 2
    np.testing.assert_allclose(u[3, :7].numpy(), (QD - mid[:7]) / half[:7])
    np.testing.assert_allclose(sig[3, :7].numpy(), var / half[:7] ** 2)
    assert torch.all(torch.isinf(sig[:, 7:]))  # 8 stats dims, 32 action dims: rest is padding
    # The measurement is a Gaussian in physical units mapped affinely: the normalized
    # standard deviation is the physical one divided by the scale.
    np.testing.assert_allclose(np.sqrt(sig[0, :7].numpy()) * half[:7], np.sqrt(var))


def test_gripper_measured_only_when_pressed() -> None:
    norm = AffineNormalizer.from_quantiles([-1.0] * 7 + [0.0], [1.0] * 7 + [1.0])
    u, sig = user_measurement(  # type: ignore[misc]
        QD, normalizer=norm, gripper_measured=True, gripper_value=1.0, gripper_var=0.01
    )
    assert u[0, 7] == pytest.approx(1.0)  # closed -> +1 in q01..q99 = 0..1
    assert sig[0, 7] == pytest.approx(0.01 / 0.5**2)
    assert torch.all(torch.isinf(sig[:, 8:]))
    with pytest.raises(ValueError, match="gripper_value"):
        user_measurement(QD, gripper_measured=True)


def test_idle_returns_none() -> None:
    assert user_measurement(np.zeros(7)) is None
    assert user_measurement(torch.zeros(7)) is None
    assert is_idle(np.zeros(6)) and not is_idle(np.array([0, 0, 1e-9, 0, 0, 0]))


def test_duck_typed_normalizer() -> None:
    class Stats:  # any object with `scale` (gain) and `normalize`
        scale = np.full(32, 0.5)

        def normalize(self, actions: torch.Tensor) -> torch.Tensor:
            return actions * 0.5

    u, sig = user_measurement(QD, normalizer=Stats(), sigma_u_var=0.04)  # type: ignore[misc]
    np.testing.assert_allclose(u[0, :7].numpy(), QD / 2, rtol=1e-6)
    np.testing.assert_allclose(sig[0, :7].numpy(), 0.01, rtol=1e-6)


def test_embedded_policy_stats_are_a_valid_normalizer() -> None:
    from assistron.policies.embedded.processor import QuantileStats

    q01 = torch.tensor([-2.0] * 7 + [0.0])
    q99 = torch.tensor([2.0] * 7 + [1.0])
    stats = QuantileStats(q01, q99, torch.zeros(8), torch.ones(8))
    u, sig = user_measurement(QD, normalizer=stats, sigma_u_var=0.04)  # type: ignore[misc]
    np.testing.assert_allclose(u[0, :7].numpy(), QD / 2, rtol=1e-6)
    np.testing.assert_allclose(sig[0, :7].numpy(), 0.01, rtol=1e-6)
    assert torch.all(torch.isinf(sig[:, 7:]))


@pytest.mark.parametrize(
    ("kwargs", "msg"),
    [
        ({"qd": np.zeros(6)}, "7 joint velocities"),
        ({"qd": np.full(7, np.nan)}, "finite"),
        ({"horizon": 0}, "horizon"),
        ({"action_dim": 7}, "action_dim"),
        ({"sigma_u_var": 0.0}, "positive"),
        ({"sigma_u_var": np.ones(3)}, "scalar or 7 values"),
        ({"normalizer": AffineNormalizer.identity(5)}, "normalizer has 5 dims"),
    ],
)
def test_errors(kwargs: dict, msg: str) -> None:  # type: ignore[type-arg]
    args = {"qd": QD, **kwargs}
    with pytest.raises(ValueError, match=msg):
        user_measurement(**args)


def test_affine_normalizer_validation_and_roundtrip() -> None:
    with pytest.raises(ValueError, match="positive"):
        AffineNormalizer(torch.zeros(3), torch.tensor([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="same 1-D"):
        AffineNormalizer(torch.zeros(3), torch.ones(4))
    n = AffineNormalizer(torch.tensor([1.0, 2.0]), torch.tensor([0.5, 4.0]))
    x = torch.randn(15, 2, dtype=torch.float64)
    torch.testing.assert_close(n.unnormalize(n.normalize(x)), x)
