"""Flow-matching time conventions and the fixed-step Euler sampler.

Assistron uses the paper's convention throughout (Appendix "Derivation of the Flow Matching
Guidance", Eq. forward process): ``a_t = t * a1 + (1 - t) * eps`` with ``alpha_t = t`` and
``sigma_t = 1 - t``, so ``t = 0`` is pure noise and ``t = 1`` is data. The conditional velocity is
``v = d a_t / dt = a1 - eps`` and the one-step estimate of the clean chunk is
``a1_hat = a_t + (1 - t) * v``.

openpi and LeRobot integrate the other way: their time ``s = 1 - t`` is noise at ``s = 1``, and
their network predicts ``v_theirs = eps - a1 = -v``; the sampler steps ``x <- x + ds * v_theirs``
with ``ds = -1/N``. The converters below are the only place where the two meet; adapters for
external policies call them and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

Velocity = Callable[[Tensor, float], Tensor]
"""A velocity field in the paper's convention: ``velocity(a_t, t) -> d a_t / dt``."""


def check_time(t: float | Tensor, name: str = "t") -> float:
    """Return ``t`` as a float after checking it lies in [0, 1]."""
    value = float(t)
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must lie in [0, 1] (paper convention: 0 noise, 1 data); got {t}")
    return value


def time_grid(num_steps: int, t_start: float = 0.0) -> list[float]:
    """The ``num_steps`` Euler evaluation times in ``[t_start, 1)``, spaced evenly."""
    if int(num_steps) != num_steps or num_steps < 1:
        raise ValueError(f"num_steps must be a positive integer; got {num_steps}")
    t_start = check_time(t_start, "t_start")
    dt = (1.0 - t_start) / num_steps
    return [t_start + i * dt for i in range(num_steps)]


def one_step_estimate(a_t: Tensor, v: Tensor, t: float) -> Tensor:
    """``a1_hat = a_t + (1 - t) v``: the one-step backward flow estimate of ``a1`` (Sec. 4)."""
    return a_t + (1.0 - t) * v


def sample(velocity: Velocity, noise: Tensor, num_steps: int = 10, t_start: float = 0.0) -> Tensor:
    """Integrate ``d a / dt = velocity(a, t)`` from ``t_start`` to 1 with fixed-step Euler.

    ``noise`` is the state at ``t_start`` (pure noise ``a_0 ~ N(0, I)`` when ``t_start = 0``).
    pi0 / pi0.5 use 10 steps, the default here.
    """
    grid = time_grid(num_steps, t_start)
    dt = (1.0 - grid[0]) / num_steps
    a = noise
    for t in grid:
        a = a + dt * velocity(a, t)
    return a


def to_openpi_time(t: float) -> float:
    """Paper time ``t`` (0 noise) -> openpi/LeRobot time ``s = 1 - t`` (1 noise)."""
    return 1.0 - t


def from_openpi_time(s: float) -> float:
    """openpi/LeRobot time ``s`` (1 noise) -> paper time ``t = 1 - s``."""
    return 1.0 - s


def velocity_from_openpi(v_theirs: Velocity) -> Velocity:
    """Wrap an openpi/LeRobot velocity ``v_theirs(x, s)`` as a paper-convention field.

    ``v(a, t) = -v_theirs(a, 1 - t)``, since their velocity points from data to noise.
    """

    def velocity(a_t: Tensor, t: float) -> Tensor:
        return -v_theirs(a_t, to_openpi_time(t))

    return velocity


def velocity_to_openpi(velocity: Velocity) -> Velocity:
    """Wrap a paper-convention field as an openpi/LeRobot one: ``v_theirs(x, s) = -v(x, 1-s)``."""

    def v_theirs(x_s: Tensor, s: float) -> Tensor:
        return -velocity(x_s, from_openpi_time(s))

    return v_theirs


def sample_openpi(v_theirs: Velocity, noise: Tensor, num_steps: int = 10) -> Tensor:
    """openpi's own sampler: Euler from ``s = 1`` (noise) to ``s = 0`` with ``ds = -1/N``.

    Kept as a reference so tests can show that both conventions produce the same samples from
    the same noise; the evaluation times are the paper grid mapped through ``s = 1 - t``.
    """
    ds = -1.0 / num_steps
    x = noise
    for t in time_grid(num_steps):
        x = x + ds * v_theirs(x, to_openpi_time(t))
    return x


def conditional_path(a1: Tensor, eps: Tensor, t: Tensor | float) -> tuple[Tensor, Tensor]:
    """Training pair of the conditional path: ``(a_t, target v)`` = ``(t a1 + (1-t) eps, a1-eps)``.

    ``t`` may be a tensor broadcastable against ``a1`` (one time per batch element).
    """
    t = torch.as_tensor(t, dtype=a1.dtype, device=a1.device)
    return t * a1 + (1.0 - t) * eps, a1 - eps
