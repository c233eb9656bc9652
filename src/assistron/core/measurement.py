"""The joystick measurement ``u`` and its variance ``Sigma_u`` for posterior guidance.

Paper Sec. 4: ``u in R^{H x D}`` is the joint velocity from IK of the user's twist, repeated
``H`` times, with likelihood ``N(a_1, Sigma_u)``, ``Sigma_u`` diagonal. Guidance acts in the
policy's *normalized* action space (docs/architecture.md), so ``u`` is normalized with the
policy's action statistics and ``Sigma_u`` is multiplied by the square of the per-dim scale;
dims that are not
measured (the gripper unless the user pressed A/B, pi0.5's padded latent dims 8..31) get
``Sigma_u = +inf``, which makes the guidance exactly zero there. ``u`` is 0 (finite) in those
dims so that ``(u - a1_hat) / (r_t^2 + inf)`` is 0, never NaN.

A zero joint velocity means the user is idle (``I_user = 0`` in Algorithm 1):
:func:`user_measurement` then returns ``None``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from assistron.core.action_space import ARM_DOF, get_action_space, measurement_gain

GRIPPER_DIM = ARM_DOF
"""The gripper's dim: right after the arm's joint velocities."""


class ActionNormalizer(Protocol):
    """What :func:`user_measurement` needs from a policy's action normalizer.

    ``normalize`` is affine per dim and ``scale = d normalize(x) / dx`` is its per-dim gain
    (normalized units per physical unit), so a physical variance ``s2`` becomes
    ``s2 * scale^2``. This is the convention of the embedded policy's ``QuantileStats``.
    """

    @property
    def scale(self) -> Any: ...

    def normalize(self, actions: torch.Tensor) -> torch.Tensor: ...


@dataclass(frozen=True, eq=False)
class AffineNormalizer:
    """``normalize(x) = (x - offset) / half_range`` per action dim; ``scale = 1 / half_range``.

    The policies' quantile normalization (openpi / LeRobot) maps q01 -> -1 and q99 -> +1, i.e.
    ``offset = (q01 + q99) / 2`` and ``half_range = (q99 - q01) / 2``: use :meth:`from_quantiles`.
    """

    offset: torch.Tensor
    half_range: torch.Tensor

    def __post_init__(self) -> None:
        off = torch.as_tensor(self.offset, dtype=torch.float64)
        hr = torch.as_tensor(self.half_range, dtype=torch.float64)
        if off.shape != hr.shape or off.ndim != 1:
            raise ValueError(
                f"offset {tuple(off.shape)} and half_range {tuple(hr.shape)}: same 1-D shape"
            )
        if not torch.all(torch.isfinite(hr) & (hr > 0)):
            raise ValueError("half_range must be positive and finite")
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "half_range", hr)

    @property
    def scale(self) -> torch.Tensor:
        """Gain ``d normalize(x) / dx = 1 / half_range`` per dim."""
        return 1.0 / self.half_range

    @classmethod
    def from_quantiles(cls, q01: Sequence[float], q99: Sequence[float]) -> AffineNormalizer:
        """Quantile normalization: q01 -> -1, q99 -> +1."""
        lo = torch.as_tensor(q01, dtype=torch.float64)
        hi = torch.as_tensor(q99, dtype=torch.float64)
        return cls((lo + hi) / 2, (hi - lo) / 2)

    @classmethod
    def identity(cls, dim: int) -> AffineNormalizer:
        """No normalization (offset 0, half range 1)."""
        return cls(torch.zeros(dim), torch.ones(dim))

    def normalize(self, actions: torch.Tensor) -> torch.Tensor:
        """Physical -> normalized, broadcasting over leading dims."""
        x = torch.as_tensor(actions)
        return (x - self.offset.to(x)) / self.half_range.to(x)

    def unnormalize(self, actions: torch.Tensor) -> torch.Tensor:
        """Normalized -> physical."""
        x = torch.as_tensor(actions)
        return x * self.half_range.to(x) + self.offset.to(x)

    def in_robot_units(self, gain: Sequence[float] | np.ndarray | torch.Tensor) -> AffineNormalizer:
        """This normalizer composed after the action space's unit change ``x_model = x / gain``
        (:func:`assistron.core.action_space.measurement_gain`): ``normalize(x / gain)`` is
        ``(x - gain * offset) / (gain * half_range)``, so ``scale`` becomes ``scale / gain``
        and a robot-unit variance ``s2`` becomes ``s2 / gain^2 * scale^2``."""
        g = torch.as_tensor(np.asarray(gain, dtype=np.float64))
        if g.shape != self.offset.shape or not torch.all(torch.isfinite(g) & (g > 0)):
            raise ValueError(
                f"gain must be {tuple(self.offset.shape)} positive finite values; got {gain!r}"
            )
        return AffineNormalizer(self.offset * g, self.half_range * g)


class _GainNormalizer:
    """``normalize(x / gain)`` for any :class:`ActionNormalizer` (gain 1 past ``len(gain)``)."""

    def __init__(self, inner: ActionNormalizer, gain: torch.Tensor) -> None:
        self.inner = inner
        every = torch.as_tensor(np.asarray(inner.scale, dtype=np.float64)).reshape(-1)
        self._gain = torch.ones_like(every)
        self._gain[: gain.numel()] = gain
        self.scale = every / self._gain

    def normalize(self, actions: torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(actions)
        return self.inner.normalize(x / self._gain.to(x))


def robot_unit_normalizer(
    normalizer: ActionNormalizer | None,
    action_space: str,
    speed: float,
    dims: int,
) -> ActionNormalizer | None:
    """The policy's normalizer (model units) composed after its action space's unit change,
    so that the user's command in robot units (rad/s) is normalized on the model's scale.

    ``dims``: the measured dims the gain covers (the executed dims; 7 joints, gripper gain 1).
    The identity space at speed 1 returns ``normalizer`` itself (bit-identical guidance).
    An :class:`AffineNormalizer` stays one (:meth:`AffineNormalizer.in_robot_units`).
    """
    if get_action_space(action_space).identity and speed == 1.0:
        return normalizer
    gain = torch.as_tensor(measurement_gain(action_space, speed, dims))
    if normalizer is None:
        normalizer = AffineNormalizer.identity(dims)
    if isinstance(normalizer, AffineNormalizer):
        full = torch.ones_like(normalizer.offset)
        full[:dims] = gain[: full.numel()]
        return normalizer.in_robot_units(full)
    return _GainNormalizer(normalizer, gain)


def user_measurement(
    qd: np.ndarray | torch.Tensor,
    horizon: int = 15,
    action_dim: int = 32,
    normalizer: ActionNormalizer | None = None,
    sigma_u_var: float | Sequence[float] | np.ndarray = 0.05,
    gripper_measured: bool = False,
    gripper_value: float | None = None,
    gripper_var: float = 0.01,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(u, Sigma_u)``, both ``(horizon, action_dim)`` in normalized space; ``None`` if idle.

    ``qd``: the IK joint velocity (7,) in rad/s. ``sigma_u_var``: measurement variance in
    physical units, (rad/s)^2, scalar or one per joint. If ``gripper_measured`` (the user
    pressed A/B), dim 7 is measured with ``gripper_value`` (0 open .. 1 closed) and variance
    ``gripper_var``; otherwise it is unmeasured (``inf``). ``normalizer``: any object with
    ``normalize`` and per-dim ``scale`` (see :class:`ActionNormalizer`); it is applied to the
    first ``len(scale)`` dims, dims past that are padding (unmeasured). ``None``: identity.
    """
    q = torch.as_tensor(np.asarray(qd, dtype=np.float64) if not torch.is_tensor(qd) else qd)
    q = q.to(torch.float64).reshape(-1)
    if q.shape != (ARM_DOF,):
        raise ValueError(f"qd must have {ARM_DOF} joint velocities, got shape {tuple(q.shape)}")
    if not torch.all(torch.isfinite(q)):
        raise ValueError("qd must be finite")
    if horizon < 1:
        raise ValueError("horizon must be >= 1")
    n_meas = ARM_DOF + int(gripper_measured)
    if action_dim < max(n_meas, ARM_DOF + 1):
        raise ValueError(f"action_dim must be >= {ARM_DOF + 1} (7 joints + gripper)")
    if gripper_measured and gripper_value is None:
        raise ValueError("gripper_measured=True needs gripper_value")
    if not torch.any(q != 0):
        return None

    var = torch.as_tensor(np.asarray(sigma_u_var, dtype=np.float64))
    if var.numel() not in (1, ARM_DOF):
        raise ValueError(f"sigma_u_var must be a scalar or {ARM_DOF} values, got {var.numel()}")
    var = torch.broadcast_to(var.reshape(-1), (ARM_DOF,)).clone()
    if gripper_measured:
        var = torch.cat([var, torch.tensor([float(gripper_var)], dtype=torch.float64)])
    if not torch.all(torch.isfinite(var) & (var > 0)):
        raise ValueError("measurement variances must be positive and finite")

    phys = torch.zeros(n_meas, dtype=torch.float64)
    phys[:ARM_DOF] = q
    if gripper_measured:
        phys[GRIPPER_DIM] = float(gripper_value)  # type: ignore[arg-type]
    u, sigma = normalized_measurement(phys, var, normalizer, action_dim)
    return (
        u.to(dtype).expand(horizon, action_dim).clone(),
        sigma.to(dtype).expand(horizon, action_dim).clone(),
    )


def normalized_measurement(
    u: torch.Tensor,
    var: torch.Tensor,
    normalizer: ActionNormalizer | None,
    action_dim: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Physical measurement -> the policy's normalized chunk space (docs/architecture.md).

    ``u`` and ``var``: ``(..., k)`` command (robot units) and variance ((robot units)^2) on the
    first ``k`` action dims; ``var = inf`` marks a dim as unmeasured. Returns ``(u_n, sigma_n)``
    of shape ``(..., action_dim)`` (float64): ``u_n = normalize(u)`` and
    ``sigma_n = var * scale^2`` on measured dims, ``u_n = 0`` and ``sigma_n = inf`` on unmeasured
    and padded dims, so guidance is exactly zero there (never NaN). Shared by
    :func:`user_measurement` (the loop) and the embedded policy's processor.
    """
    u = torch.as_tensor(u, dtype=torch.float64)
    var = torch.broadcast_to(torch.as_tensor(var, dtype=torch.float64), u.shape)
    k = u.shape[-1]
    if k > action_dim:
        raise ValueError(f"measurement has {k} dims, more than the action_dim {action_dim}")
    measured = torch.isfinite(var)
    if torch.any(var[measured] <= 0):
        raise ValueError("measurement variances must be positive (inf = unmeasured)")
    if normalizer is None:
        scale = torch.ones(k, dtype=torch.float64)
        norm = u
    else:
        every = torch.as_tensor(np.asarray(normalizer.scale, dtype=np.float64)).reshape(-1)
        if every.numel() < k:
            raise ValueError(f"normalizer has {every.numel()} dims, need >= {k} measured dims")
        scale = every[:k]
        padded = torch.zeros((*u.shape[:-1], every.numel()), dtype=torch.float64)
        padded[..., :k] = u
        norm = torch.as_tensor(normalizer.normalize(padded), dtype=torch.float64)[..., :k]
    on = measured.reshape(-1, k).any(dim=0)  # dims measured at any step of the horizon
    if not torch.all(torch.isfinite(scale[on]) & (scale[on] > 0)):
        raise ValueError("normalizer scale must be positive and finite on the measured dims")
    shape = (*u.shape[:-1], action_dim)
    u_n = torch.zeros(shape, dtype=torch.float64)
    u_n[..., :k] = torch.where(measured, norm, torch.zeros_like(norm))
    sigma_n = torch.full(shape, float("inf"), dtype=torch.float64)
    sigma_n[..., :k] = torch.where(measured, var * scale**2, torch.full_like(var, float("inf")))
    return u_n, sigma_n


def is_idle(twist: np.ndarray) -> bool:
    """``I_user = 0``: the (deadzoned) twist is exactly zero."""
    return not bool(np.any(np.asarray(twist) != 0))


def guidance_measurement(
    guidance: Any,
    horizon: int,
    action_dim: int,
    normalizer: ActionNormalizer | None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(u_n, sigma_n)`` of an :class:`assistron.core.interfaces.Guidance` for a policy's layout.

    A (7,) ``qd`` is repeated over the horizon exactly as :func:`user_measurement` does; an
    (H, 7) ``qd`` gives one measurement per chunk step. ``None`` when the command is all zeros
    (the user is idle: ``I_user = 0``, plain unguided inference).
    """
    got = _measurement(guidance, horizon, action_dim, normalizer, dtype)
    start = int(getattr(guidance, "start", 0))
    if got is None or start == 0:
        return got
    u, sigma = got
    sigma = sigma.clone()
    sigma[:start] = float("inf")  # those steps belong to the frozen prefix
    return u, sigma


def _measurement(
    guidance: Any,
    horizon: int,
    action_dim: int,
    normalizer: ActionNormalizer | None,
    dtype: torch.dtype,
) -> tuple[torch.Tensor, torch.Tensor] | None:
    qd = np.asarray(guidance.qd, dtype=np.float64)
    grip = guidance.gripper
    if qd.ndim == 1:
        return user_measurement(
            qd,
            horizon,
            action_dim,
            normalizer,
            guidance.variance,
            grip is not None,
            grip,
            guidance.gripper_variance,
            dtype,
        )
    if qd.shape != (horizon, ARM_DOF):
        raise ValueError(
            f"a per-step measurement must have shape ({horizon}, {ARM_DOF}) for this policy's "
            f"horizon; got {qd.shape}"
        )
    if not np.any(qd != 0):
        return None
    var = np.broadcast_to(np.asarray(guidance.variance, dtype=np.float64).reshape(-1), (ARM_DOF,))
    n = ARM_DOF + int(grip is not None)
    phys = np.zeros((horizon, n))
    phys[:, :ARM_DOF] = qd
    variances = np.empty((horizon, n))
    variances[:, :ARM_DOF] = var
    if grip is not None:
        phys[:, GRIPPER_DIM] = grip
        variances[:, GRIPPER_DIM] = guidance.gripper_variance
    u, sigma = normalized_measurement(
        torch.as_tensor(phys), torch.as_tensor(variances), normalizer, action_dim
    )
    return u.to(dtype), sigma.to(dtype)
