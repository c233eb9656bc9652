"""A LeRobot flow-matching policy as an Assistron :class:`~assistron.core.interfaces.ChunkPolicy`.

``plan(request)`` turns the Assistron observation into lerobot's batch (its own preprocessor:
normalization, tokenizer), draws the initial noise from ``request.generator`` and

* unguided (no guidance, or an idle command): ``policy.predict_action_chunk(batch, noise=...)``
  exactly as lerobot runs it;
* a blender with in-loop guidance (posterior guidance: ``Blender.denoiser``, through
  :func:`~assistron.control.blenders.loop_guide`): the same call with :class:`~.seam.GuidedDenoiser`
  installed in lerobot's RTC hook, so the guidance acts inside lerobot's own Euler loop;
* the other blenders (linear, diffusion, direct): ``make_blender(...).fuse`` on the policy's
  velocity field taken through the same hook (:func:`~.seam.capture_velocity`).

The chunk is unnormalized with the checkpoint's postprocessor, the executed dims are taken
(``ObservationMap.action_indices``) and converted from the model's action space to robot units
(:mod:`assistron.core.action_space`: rad/s as they are; DROID's 1.0 = 3 rad/s). The user's command
goes the other way: robot units -> the model's action space -> the checkpoint's own action
statistics (``measurement_normalizer``, the two composed); padded dims are never guided.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from assistron.control.blenders import loop_guide, make_blender
from assistron.core.action_space import DEFAULT_ACTION_SPACE
from assistron.core.flow import Velocity
from assistron.core.interfaces import ActionLayout, ChunkRequest
from assistron.core.measurement import (
    AffineNormalizer,
    guidance_measurement,
    robot_unit_normalizer,
)
from assistron.errors import ConfigError
from assistron.policies.base import FlowChunkPolicy, check_actions, executed, prefix_target
from assistron.policies.lerobot.seam import (
    GuidedDenoiser,
    PrefixDenoiser,
    capture_velocity,
    lerobot_seam,
    real_time_chunking,
)

logger = logging.getLogger(__name__)

ACTION_KEY = "action"


@dataclass(frozen=True)
class ObservationMap:
    """How Assistron's observation becomes a LeRobot batch, and which action dims execute.

    ``cameras``: Assistron image key -> the checkpoint's image feature. ``state``: Assistron
    keys concatenated, in order, into ``state_key``. ``action_indices``: the checkpoint's output
    action dims that Assistron executes (7 joint velocities rad/s, then the gripper 0..1).
    The defaults are the feature names of DROID-style checkpoints (LeRobot's DROID dataset).
    """

    cameras: Mapping[str, str] = field(
        default_factory=lambda: {
            "exterior_image": "observation.images.exterior_image_1_left",
            "wrist_image": "observation.images.wrist_image_left",
        }
    )
    state: tuple[str, ...] = ("joint_position", "gripper_position")
    state_key: str = "observation.state"
    action_indices: tuple[int, ...] = tuple(range(8))

    def __post_init__(self) -> None:
        if not self.cameras:
            raise ConfigError("ObservationMap.cameras is empty: map at least one camera")
        idx = tuple(int(i) for i in self.action_indices)
        if len(set(idx)) != len(idx) or min(idx, default=-1) < 0:
            raise ConfigError(f"action_indices must be distinct dims >= 0; got {idx}")
        object.__setattr__(self, "action_indices", idx)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form (the ``features`` of a checkpoint's ``assistron.json``)."""
        return {
            "cameras": dict(self.cameras),
            "state": list(self.state),
            "state_key": self.state_key,
            "action_indices": list(self.action_indices),
        }

    @classmethod
    def from_dict(cls, d: Any, source: str = "the mapping") -> ObservationMap:
        """Inverse of :meth:`to_dict`; a wrong key or value is a ConfigError naming ``source``."""
        known = {"cameras", "state", "state_key", "action_indices"}
        if not isinstance(d, Mapping) or set(d) - known:
            extra = sorted(set(d) - known) if isinstance(d, Mapping) else type(d).__name__
            raise ConfigError(
                f"{source}: features must be a dict with keys {sorted(known)}; got {extra}"
            )
        cams, state = d.get("cameras", {}), d.get("state", [])
        ok = (
            isinstance(cams, Mapping)
            and all(isinstance(k, str) and isinstance(v, str) for k, v in cams.items())
            and isinstance(state, list | tuple)
            and all(isinstance(s, str) for s in state)
            and isinstance(d.get("state_key", ""), str)
            and all(
                isinstance(i, int) and not isinstance(i, bool) for i in d.get("action_indices", [])
            )
        )
        if not ok:
            raise ConfigError(
                f"{source}: features.cameras maps names to names, features.state lists "
                "observation keys and features.action_indices lists ints; fix the file"
            )
        default = cls()
        return cls(
            cameras=dict(cams) if "cameras" in d else default.cameras,
            state=tuple(state) if "state" in d else default.state,
            state_key=d.get("state_key", default.state_key),
            action_indices=tuple(d.get("action_indices", default.action_indices)),
        )

    def frame(self, observation: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The raw lerobot frame: (H, W, 3) uint8 images and a float32 state vector."""
        missing = [k for k in (*self.cameras, *self.state) if k not in observation]
        if missing:
            raise ValueError(
                f"observation lacks {missing}; the LeRobot backend reads {list(self.cameras)} "
                f"and {list(self.state)} (change them with ObservationMap)"
            )
        out: dict[str, np.ndarray] = {}
        for name, key in self.cameras.items():
            img = np.ascontiguousarray(observation[name])
            if img.ndim != 3 or img.shape[-1] != 3 or img.dtype != np.uint8:
                raise ValueError(f"{name} must be an (H, W, 3) uint8 image; got {img.shape}")
            out[key] = img.copy()
        parts = [np.asarray(observation[k], dtype=np.float32).reshape(-1) for k in self.state]
        out[self.state_key] = np.concatenate(parts)
        return out


class LeRobotFlowPolicy(FlowChunkPolicy):
    """A LeRobot flow-matching policy (pi0.5, pi0, SmolVLA) with its pre/post processors.

    ``policy``: a lerobot ``PreTrainedPolicy`` whose loop is ``euler_integrate`` (frozen here:
    eval mode, no parameter gradients). ``preprocessor`` / ``postprocessor``: the checkpoint's
    pipelines (normalization statistics, tokenizer). ``fps``: the chunk's control rate.
    ``action_space`` / ``speed``: the unit of the checkpoint's actions and the fraction of its
    trained speed to run at (:mod:`assistron.core.action_space`; ``droid`` for openpi's pi05_droid).
    """

    def __init__(
        self,
        policy: Any,
        preprocessor: Any,
        postprocessor: Any,
        features: ObservationMap | None = None,
        fps: float = 15.0,
        action_space: str = DEFAULT_ACTION_SPACE,
        speed: float = 1.0,
    ) -> None:
        self.policy = policy.eval().requires_grad_(False)
        self.preprocessor, self.postprocessor = preprocessor, postprocessor
        self.features = features or ObservationMap()
        cfg = policy.config
        self._check_config(cfg)
        self.state_dim = int(cfg.input_features[self.features.state_key].shape[0])
        self.output_dim = int(cfg.output_features[ACTION_KEY].shape[0])
        self.device = next(policy.parameters()).device
        self.layout = ActionLayout(
            horizon=int(cfg.chunk_size),
            action_dim=int(cfg.max_action_dim),
            executed_dims=len(self.features.action_indices),
            fps=fps,
            action_space=action_space,
            speed=speed,
        )
        self._indices = list(self.features.action_indices)
        self.action_normalizer = self._probe_normalizer()
        self.model_normalizer = AffineNormalizer(
            self.action_normalizer.offset[self._indices],
            self.action_normalizer.half_range[self._indices],
        )
        """The executed dims' normalization in the model's own units."""
        lay = self.layout
        self.measurement_normalizer = robot_unit_normalizer(
            self.model_normalizer, lay.action_space, lay.speed, lay.executed_dims
        )
        """Robot units (the user's rad/s) -> the normalized chunk space: the action space's
        gain, then the checkpoint's statistics (``model_normalizer`` itself for rad/s)."""

    # ------------------------------------------------------------------ set-up checks
    def _check_config(self, cfg: Any) -> None:
        if getattr(cfg, "use_relative_actions", False):
            raise ConfigError(
                "this checkpoint predicts actions relative to the state; Assistron executes "
                "joint velocities: use a checkpoint trained on absolute joint velocities"
            )
        if cfg.rtc_config is not None and cfg.rtc_config.enabled:
            logger.info("disabling the checkpoint's RTC config: Assistron plans whole chunks")
            cfg.rtc_config = None
        images = set(cfg.image_features)
        unknown = [k for k in self.features.cameras.values() if k not in images]
        if unknown:
            raise ConfigError(
                f"cameras {unknown} are not image features of this checkpoint "
                f"({sorted(images)}); map them with ObservationMap(cameras=...)"
            )
        if self.features.state_key not in cfg.input_features:
            raise ConfigError(
                f"the checkpoint has no state feature {self.features.state_key!r}; set "
                "ObservationMap(state_key=...)"
            )
        out_dim = cfg.output_features[ACTION_KEY].shape[0]
        if max(self.features.action_indices) >= out_dim:
            raise ConfigError(
                f"action_indices {self.features.action_indices} exceed the checkpoint's "
                f"{out_dim} action dims; set ObservationMap(action_indices=...)"
            )

    def _probe_normalizer(self) -> AffineNormalizer:
        """The checkpoint's action normalization, read off its own postprocessor.

        Every lerobot action normalization (quantiles, mean/std, min/max, identity) is affine
        per dim, so ``unnormalize(0)`` is the offset and ``unnormalize(1) - unnormalize(0)``
        the half range: ``normalize(x) = (x - offset) / half_range``.
        """
        zero = torch.zeros(1, self.output_dim, device=self.device)
        lo = self.postprocessor(zero)[0].double().cpu()
        hi = self.postprocessor(zero + 1)[0].double().cpu()
        if not torch.all(torch.isfinite(hi - lo) & (hi - lo > 0)):
            raise ConfigError(
                "the checkpoint's action statistics give a non-positive range on some dim; "
                "fix its normalization stats (q01 < q99, std > 0)"
            )
        return AffineNormalizer(lo, hi - lo)

    # ------------------------------------------------------------------ FlowChunkPolicy
    def encode(self, observation: Mapping[str, Any], prompt: str | None = None) -> dict[str, Any]:
        """The preprocessed lerobot batch (normalized state, tokens) for one observation."""
        from lerobot.policies.utils import prepare_observation_for_inference

        if prompt is None:
            prompt = observation.get("prompt", observation.get("task", ""))
        frame = self.features.frame(observation)
        got = frame[self.features.state_key].shape[0]
        if got != self.state_dim:
            raise ValueError(
                f"the checkpoint's state has {self.state_dim} dims but {list(self.features.state)} "
                f"give {got}; map the state with ObservationMap(state=...)"
            )
        batch = prepare_observation_for_inference(frame, self.device, str(prompt))
        return self.preprocessor(batch)

    def velocity_fn(self, features: dict[str, Any]) -> Velocity:
        """The policy's velocity field for a preprocessed batch (paper convention)."""
        noise = torch.zeros(1, self.layout.horizon, self.layout.action_dim, device=self.device)
        return capture_velocity(self.policy, features, noise)

    def sample_noise(
        self, batch: int | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Standard normal ``(chunk_size, max_action_dim)`` noise (or a batch), float32, CPU."""
        shape = (self.layout.horizon, self.layout.action_dim)
        return torch.randn(shape if batch is None else (batch, *shape), generator=generator)

    def unnormalize(self, chunk: Tensor) -> Tensor:
        """Normalized ``(H, max_action_dim)`` (or ``(1, H, .)``) -> executed ``(H, dims)`` in
        the model's action space (``plan`` converts them to robot units)."""
        x = chunk if chunk.ndim == 3 else chunk[None]
        actions = self.postprocessor(x[..., : self.output_dim].float())
        return actions[0][:, self._indices]

    def robot_normalizer(self) -> AffineNormalizer:
        """Robot units -> normalized, on the executed dims (built in robot units already)."""
        return self.measurement_normalizer

    def normalized_guidance(self, request: ChunkRequest) -> tuple[Tensor, Tensor] | None:
        """``(u_n, sigma_n)`` on the chunk: the executed dims placed at ``action_indices``."""
        if request.guidance is None:
            return None
        lay = self.layout
        got = guidance_measurement(
            request.guidance, lay.horizon, lay.executed_dims, self.measurement_normalizer
        )
        if got is None:
            return None
        u = torch.zeros(lay.horizon, lay.action_dim)
        sigma = torch.full((lay.horizon, lay.action_dim), float("inf"))
        u[:, self._indices], sigma[:, self._indices] = got
        return u, sigma

    # ------------------------------------------------------------------ planning
    def plan(self, request: ChunkRequest) -> np.ndarray:
        """Executed actions ``(chunk_size, dims)`` in robot units (see ``ChunkPolicy``)."""
        batch = self.encode(request.observation, request.prompt)
        noise = self._noise(request)
        measurement = self.normalized_guidance(request)
        prefix = self._prefix(request)
        if measurement is None:
            rtc = None if prefix is None else PrefixDenoiser(prefix[0])
            chunk = self.sample(batch, noise, request.num_steps, rtc, prefix)
        else:
            chunk = self._fuse(batch, noise, request, *measurement, prefix=prefix)
        actions = self.unnormalize(chunk.detach()).cpu().numpy().astype(np.float64)
        return check_actions(executed(actions, self.layout), self.layout)

    def sample(
        self,
        batch: dict[str, Any],
        noise: Tensor,
        num_steps: int = 10,
        guidance: Any = None,
        prefix: tuple[Any, dict[str, Any]] | None = None,
    ) -> Tensor:
        """lerobot's ``predict_action_chunk`` from ``noise`` (lerobot's own unguided loop, or
        with ``guidance`` in its RTC hook; ``prefix``: LeRobot's own RTC arguments, the
        previous chunk's rest): ``(1, H, output_dim)`` normalized actions."""
        kwargs = {} if prefix is None else prefix[1]
        with lerobot_seam(self.policy, guidance, num_steps):
            return self.policy.predict_action_chunk(dict(batch), noise=noise, **kwargs)

    def _prefix(self, request: ChunkRequest) -> tuple[Any, dict[str, Any]] | None:
        """LeRobot's RTC processor and its ``predict_action_chunk`` arguments for the request's
        frozen prefix (normalized like the user's command, placed at ``action_indices``)."""
        if request.prefix is None:
            return None
        lay = self.layout
        k = min(len(request.prefix), lay.horizon)
        target, _ = prefix_target(
            request.prefix, lay.horizon, lay.executed_dims, self.robot_normalizer(), 0
        )
        prev = torch.zeros(1, k, lay.action_dim)
        prev[0, :, self._indices] = target[:k].to(prev)
        h_exec = min(k if request.execution_horizon is None else request.execution_horizon, k)
        kwargs = {
            "inference_delay": min(request.inference_delay, h_exec),
            "prev_chunk_left_over": prev.to(self.device),
            "execution_horizon": h_exec,
        }
        return real_time_chunking(h_exec), kwargs

    def _noise(self, request: ChunkRequest) -> Tensor:
        lay = self.layout
        noise = request.noise
        if noise is None:
            noise = self.sample_noise(generator=request.generator)
        noise = torch.as_tensor(noise).to(self.device, torch.float32)
        if noise.ndim == 2:
            noise = noise[None]
        if tuple(noise.shape) != (1, lay.horizon, lay.action_dim):
            raise ValueError(
                f"noise must have shape ({lay.horizon}, {lay.action_dim}) for this policy; "
                f"got {tuple(noise.shape)}"
            )
        return noise

    def _fuse(
        self,
        batch: dict[str, Any],
        noise: Tensor,
        request: ChunkRequest,
        u: Tensor,
        sigma: Tensor,
        prefix: tuple[Any, dict[str, Any]] | None = None,
    ) -> Tensor:
        g = request.guidance
        assert g is not None
        blender = make_blender(g.blender, g.params)
        u, sigma = u.to(noise), sigma.to(noise)
        guide = loop_guide(blender, u, sigma)
        if guide is not None:
            denoiser = GuidedDenoiser(guide, rtc=None if prefix is None else prefix[0])
            return self.sample(batch, noise, request.num_steps, denoiser, prefix)
        velocity = self.velocity_fn(batch) if blender.uses_policy else _no_velocity
        return blender.fuse(velocity, noise[0], u, sigma, request.num_steps)[None]

    def reset(self) -> None:
        """Clear the lerobot policy's observation queues (new episode)."""
        self.policy.reset()


def _no_velocity(a: Tensor, t: float) -> Tensor:
    raise RuntimeError("this blender does not use the policy's velocity field")
