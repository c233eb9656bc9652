"""What every in-process flow-matching backend shares: :meth:`FlowChunkPolicy.plan`.

A backend that exposes its velocity field in the paper's time convention (``encode``,
``velocity_fn``, ``sample_noise``, ``unnormalize`` and a ``measurement_normalizer``) gets the
:class:`~assistron.core.interfaces.ChunkPolicy` call by inheriting this mixin: the user's command is
normalized with the backend's own statistics (padded dims unmeasured), fused by the requested
blender (:mod:`assistron.control.blenders`), and the chunk is checked before it leaves. Both go
through the layout's action space (:mod:`assistron.core.action_space`): the chunk from model units
to robot units, the command from robot units to model units, by the same gain (rad/s: the
identity, so nothing changes for the embedded and state policies).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from assistron.control.blenders import make_blender
from assistron.core.action_space import to_robot_units
from assistron.core.flow import sample
from assistron.core.guidance import prefix_guided_velocity, prefix_weights
from assistron.core.interfaces import ActionLayout, ChunkRequest, check_chunk
from assistron.core.measurement import (
    ActionNormalizer,
    guidance_measurement,
    normalized_measurement,
    robot_unit_normalizer,
)


class FlowChunkPolicy:
    """Mixin: ``plan(request)`` from a velocity field. Subclasses set ``layout`` and provide the
    four methods below plus ``measurement_normalizer`` (gain convention of
    :class:`assistron.core.measurement.ActionNormalizer`, ``None`` = identity)."""

    layout: ActionLayout
    if TYPE_CHECKING:  # read-only here: a backend assigns it or overrides it with a property

        @property
        def measurement_normalizer(self) -> ActionNormalizer | None: ...

    else:
        measurement_normalizer: ActionNormalizer | None = None

    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> Any:
        raise NotImplementedError

    def velocity_fn(self, features: Any) -> Callable[[torch.Tensor, float], torch.Tensor]:
        raise NotImplementedError

    def sample_noise(
        self, batch: int | None = None, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        raise NotImplementedError

    def unnormalize(self, chunk: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def normalized_guidance(
        self, request: ChunkRequest
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(u_n, sigma_n)`` of the request's guidance in this policy's chunk space, or None."""
        if request.guidance is None:
            return None
        lay = self.layout
        normalizer = self.robot_normalizer()
        return guidance_measurement(request.guidance, lay.horizon, lay.action_dim, normalizer)

    def robot_normalizer(self) -> ActionNormalizer | None:
        """Robot units (rad/s, gripper) -> this policy's normalized space, through its action
        space's unit change: for the user's command and for the frozen prefix alike."""
        lay = self.layout
        return robot_unit_normalizer(
            self.measurement_normalizer, lay.action_space, lay.speed, lay.executed_dims
        )

    def with_prefix(self, velocity: Any, request: ChunkRequest) -> Any:
        """``velocity`` with real-time chunking's prefix guidance when the request carries the
        executing chunk's rest (:func:`assistron.core.guidance.prefix_guided_velocity`; the user's
        measurement, placed after the delay, then adds to it in the same Euler step)."""
        if request.prefix is None:
            return velocity
        lay = self.layout
        target, weights = prefix_target(
            request.prefix,
            lay.horizon,
            lay.action_dim,
            self.robot_normalizer(),
            request.inference_delay,
            request.execution_horizon,
        )
        return prefix_guided_velocity(velocity, target, weights)

    observation_keys: tuple[str, ...] | None = None
    """The observation keys ``encode`` reads (None: it does not say); the lockstep worker
    reads, and so renders, only these."""

    def encode_batch(self, observations: Sequence[Mapping[str, Any]], prompts: list[str]) -> Any:
        """Features of several observations at once: their :attr:`observation_keys` stacked
        (:func:`assistron.policies.batch.stack_observations`), one prompt each."""
        from assistron.policies.batch import stack_observations

        keys = self.observation_keys or tuple(observations[0])
        return self.encode(stack_observations(observations, keys), prompts)  # type: ignore[arg-type]

    def with_prefix_batch(self, velocity: Any, requests: Sequence[ChunkRequest]) -> Any:
        """:meth:`with_prefix` for a batch: each row's own prefix target and weights, zero
        weights (exactly no prefix guidance) on rows without a prefix."""
        if all(r.prefix is None for r in requests):
            return velocity
        lay = self.layout
        targets = torch.zeros(len(requests), lay.horizon, lay.action_dim)
        weights = torch.zeros_like(targets)
        for i, r in enumerate(requests):
            if r.prefix is not None:
                targets[i], weights[i] = prefix_target(
                    r.prefix,
                    lay.horizon,
                    lay.action_dim,
                    self.robot_normalizer(),
                    r.inference_delay,
                    r.execution_horizon,
                )
        return prefix_guided_velocity(velocity, targets, weights)

    def plan_batch(self, requests: Sequence[ChunkRequest]) -> list[np.ndarray]:
        """:meth:`plan` for several requests in one encoder pass and one denoising loop
        (:func:`assistron.policies.batch.plan_flow_batch`); each chunk is the request's own,
        up to float rounding."""
        if len(requests) == 1:
            return [self.plan(requests[0])]
        from assistron.policies.batch import plan_flow_batch

        return plan_flow_batch(self, requests)

    def plan(self, request: ChunkRequest) -> np.ndarray:
        """Executed actions ``(horizon, executed_dims)`` in robot units (see ``ChunkPolicy``)."""
        features = self.encode(request.observation, request.prompt)
        velocity = self.with_prefix(self.velocity_fn(features), request)
        noise = request.noise
        if noise is None:
            noise = self.sample_noise(generator=request.generator)
        measurement = self.normalized_guidance(request)
        if measurement is None:
            with torch.no_grad():
                chunk = sample(velocity, noise, request.num_steps)
        else:
            g = request.guidance
            blender = make_blender(g.blender, g.params)  # type: ignore[union-attr]
            u, sigma = measurement
            chunk = blender.fuse(velocity, noise, u.to(noise), sigma.to(noise), request.num_steps)
        actions = self.unnormalize(chunk.detach()).cpu().numpy().astype(np.float64)
        return check_actions(executed(actions, self.layout), self.layout)


def executed(actions: np.ndarray, layout: ActionLayout) -> np.ndarray:
    """Model actions -> robot units by the layout's action space (the identity for rad/s)."""
    return to_robot_units(actions, layout.action_space, layout.speed)


def check_actions(actions: np.ndarray, layout: ActionLayout) -> np.ndarray:
    """``actions`` if it is a finite ``(horizon, executed_dims)`` chunk, else PolicyOutputError
    (:func:`assistron.core.interfaces.check_chunk`)."""
    return check_chunk(actions, layout)


def prefix_target(
    prefix: np.ndarray,
    horizon: int,
    action_dim: int,
    normalizer: ActionNormalizer | None,
    delay: int,
    execution_horizon: int | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Real-time chunking's target and weights for a policy's chunk: the frozen ``prefix``
    (``(k, dims)`` robot units, the executing chunk's rest) normalized like the user's command
    (:func:`normalized_measurement`) and padded to ``(horizon, action_dim)``, and the soft
    weights (:func:`assistron.core.guidance.prefix_weights`) on the prefix's dims, 0 elsewhere."""
    p = torch.as_tensor(np.asarray(prefix, dtype=np.float64))[:horizon]
    k, dims = p.shape
    ones = torch.ones_like(p)
    target, _ = normalized_measurement(p, ones, normalizer, action_dim)
    full = torch.zeros(horizon, action_dim, dtype=torch.float64)
    full[:k] = target
    h_exec = min(k if execution_horizon is None else execution_horizon, k, horizon)
    steps = prefix_weights(min(delay, h_exec), h_exec, horizon).to(torch.float64)
    weights = torch.zeros(horizon, action_dim, dtype=torch.float64)
    weights[:, :dims] = steps[:, None]
    return full.to(dtype), weights.to(dtype)
