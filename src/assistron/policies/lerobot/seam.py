"""The seam into LeRobot's denoising loop: its real-time-chunking (RTC) hook.

LeRobot's flow-matching policies (pi0, pi0.5, SmolVLA, ...) integrate with
``lerobot.policies.common.flow_matching.euler_integrate``; with RTC enabled each Euler step asks
``rtc_processor.denoise_step(x_t=..., time=..., original_denoise_step_partial=...)`` for its
velocity. A stand-in for lerobot's ``RTCProcessor`` converts that velocity to the paper's time
convention (:mod:`assistron.core.flow`), adds :func:`assistron.core.guidance.guided_velocity` and
converts back; LeRobot's loop, network and caches stay untouched. The executing chunk's rest goes
in as ``prev_chunk_left_over`` (LeRobot's ``RTCProcessor`` inpaints it, :func:`real_time_chunking`)
in the same Euler step. :func:`capture_velocity` hands out the velocity field itself (linear and
diffusion blenders, tests). Nothing here imports lerobot at module import; :func:`lerobot_seam`
imports its ``RTCConfig`` when it runs.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch import Tensor

from assistron.core.flow import Velocity, velocity_from_openpi, velocity_to_openpi
from assistron.core.guidance import Jacobian, Measurement, guided_velocity

Partial = Callable[..., Tensor]
"""lerobot's ``original_denoise_step_partial``: ``x_t -> v_theirs`` at one step's time."""


class _SeamProcessor:
    """What ``euler_integrate`` and the policies need from an RTC processor besides
    ``denoise_step``: a config (pi0.5 reads ``rtc_config.mode``) and no debug tracking."""

    rtc_config: Any = None

    def is_debug_enabled(self) -> bool:
        return False

    def track(self, *args: Any, **kwargs: Any) -> None:
        return None


def _refuse_prefix(prev_chunk_left_over: Tensor | None) -> None:
    if prev_chunk_left_over is not None:
        raise ValueError(
            "the velocity-capturing seam takes no previous chunk: pass the prefix through "
            "PosteriorDenoiser / PrefixDenoiser (they run LeRobot's own RTCProcessor)"
        )


def real_time_chunking(execution_horizon: int, max_guidance_weight: float = 10.0) -> Any:
    """LeRobot's own ``RTCProcessor`` (guided mode, LINEAR prefix schedule)."""
    from lerobot.configs import RTCAttentionSchedule
    from lerobot.policies.rtc.configuration_rtc import RTCConfig
    from lerobot.policies.rtc.modeling_rtc import RTCProcessor

    cfg = RTCConfig(
        enabled=True,
        mode="guided",
        execution_horizon=int(execution_horizon),
        max_guidance_weight=max_guidance_weight,
        prefix_attention_schedule=RTCAttentionSchedule.LINEAR,
    )
    return RTCProcessor(cfg)


def _with_prefix(
    rtc: Any,
    partial: Partial,
    prev: Tensor | None,
    delay: int | None,
    time: float | Tensor,
    horizon: int | None,
) -> Partial:
    """``partial`` wrapped in LeRobot's RTC prefix guidance when there is a previous chunk."""
    if rtc is None or prev is None:
        return partial
    return lambda x: rtc.denoise_step(x, prev, delay or 0, time, partial, horizon)


class PrefixDenoiser(_SeamProcessor):
    """Real-time chunking alone (AUTO, asynchronous): LeRobot's ``RTCProcessor.denoise_step``
    on the previous chunk's rest."""

    def __init__(self, rtc: Any) -> None:
        self.rtc = rtc

    def denoise_step(
        self,
        x_t: Tensor,
        prev_chunk_left_over: Tensor | None,
        inference_delay: int | None,
        time: float | Tensor,
        original_denoise_step_partial: Partial,
        execution_horizon: int | None = None,
    ) -> Tensor:
        step = _with_prefix(
            self.rtc,
            original_denoise_step_partial,
            prev_chunk_left_over,
            inference_delay,
            time,
            execution_horizon,
        )
        return step(x_t)


class GuidedDenoiser(_SeamProcessor):
    """A blender's in-loop guidance (:meth:`assistron.control.blenders.Blender.denoiser`) as
    lerobot's RTC ``denoise_step``: ``guide`` maps the policy's velocity field (paper convention)
    to the
    guided one; ``rtc``: LeRobot's own ``RTCProcessor`` for a previous chunk's rest, or None."""

    def __init__(self, guide: Callable[[Velocity], Velocity], rtc: Any = None) -> None:
        self.rtc = rtc
        self._partial: Partial | None = None
        paper = velocity_from_openpi(self._their_velocity)
        self._guided_theirs = velocity_to_openpi(guide(paper))

    def _their_velocity(self, x: Tensor, s: float) -> Tensor:
        # the partial is bound to this step's time s; it takes only x
        assert self._partial is not None
        return self._partial(x)

    def denoise_step(
        self,
        x_t: Tensor,
        prev_chunk_left_over: Tensor | None,
        inference_delay: int | None,
        time: float | Tensor,
        original_denoise_step_partial: Partial,
        execution_horizon: int | None = None,
    ) -> Tensor:
        """The guided velocity in lerobot's convention (``time``: 1 = noise, 0 = actions); with a
        previous chunk, guided on top of LeRobot's RTC prefix guidance."""
        self._partial = _with_prefix(
            self.rtc,
            original_denoise_step_partial,
            prev_chunk_left_over,
            inference_delay,
            time,
            execution_horizon,
        )
        try:
            return self._guided_theirs(x_t, float(time))
        finally:
            self._partial = None


class PosteriorDenoiser(GuidedDenoiser):
    """Posterior guidance (paper Sec. 4) as lerobot's RTC ``denoise_step``.

    ``measurement``: the user's ``u`` and ``Sigma_u`` in the policy's normalized chunk space,
    shape ``(chunk_size, max_action_dim)`` (``inf`` = unmeasured, e.g. padded dims). The rest
    are the parameters of :func:`assistron.core.guidance.guided_velocity`.
    """

    def __init__(
        self,
        measurement: Measurement,
        jacobian: Jacobian = "identity",
        max_weight: float | None = None,
        prior_std: float = 1.0,
        rtc: Any = None,
    ) -> None:
        self.measurement = measurement

        def guide(velocity: Velocity) -> Velocity:
            return guided_velocity(velocity, measurement, None, jacobian, max_weight, prior_std)

        super().__init__(guide, rtc)


class _Captured(Exception):
    """Raised by :class:`_Capture` to stop the loop once the velocity field is in hand."""


class _Capture(_SeamProcessor):
    """Keeps the first step's ``original_denoise_step_partial`` and stops the loop."""

    partial: Partial | None = None
    time: float = float("nan")

    def denoise_step(
        self,
        x_t: Tensor,
        prev_chunk_left_over: Tensor | None,
        inference_delay: int | None,
        time: float | Tensor,
        original_denoise_step_partial: Partial,
        execution_horizon: int | None = None,
    ) -> Tensor:
        _refuse_prefix(prev_chunk_left_over)
        self.partial, self.time = original_denoise_step_partial, float(time)
        raise _Captured


def steps_attribute(config: Any) -> str:
    """The config field holding the Euler step count (pi0/pi0.5 vs SmolVLA naming)."""
    for name in ("num_inference_steps", "num_steps"):
        if hasattr(config, name):
            return name
    raise ValueError(
        f"{type(config).__name__} has neither num_inference_steps nor num_steps; this LeRobot "
        "policy does not use the flow-matching loop Assistron guides"
    )


def _configs(policy: Any) -> list[Any]:
    """The policy's config and its model's (the same object in lerobot, checked anyway)."""
    configs = [policy.config]
    inner = getattr(policy.model, "config", None)
    if inner is not None and inner is not policy.config:
        configs.append(inner)
    return configs


@contextmanager
def lerobot_seam(policy: Any, processor: _SeamProcessor | None, num_steps: int) -> Iterator[None]:
    """Within the block, ``policy`` denoises in ``num_steps`` Euler steps and, if ``processor``
    is given, asks it for every step's velocity (RTC enabled, mode "guided"). Everything is
    restored on exit. Not thread-safe: one call at a time per policy."""
    configs = _configs(policy)
    attr = steps_attribute(policy.config)
    saved = [(c, c.rtc_config, getattr(c, attr)) for c in configs]
    saved_processors = (policy.rtc_processor, policy.model.rtc_processor)
    rtc = None
    if processor is not None:
        from lerobot.policies.rtc.configuration_rtc import RTCConfig

        rtc = RTCConfig(enabled=True, mode="guided")
        processor.rtc_config = rtc
    try:
        for c in configs:
            setattr(c, attr, int(num_steps))
            c.rtc_config = rtc
        if processor is not None:
            policy.rtc_processor = policy.model.rtc_processor = processor
        yield
    finally:
        for c, rtc_config, steps in saved:
            c.rtc_config = rtc_config
            setattr(c, attr, steps)
        policy.rtc_processor, policy.model.rtc_processor = saved_processors


def capture_velocity(policy: Any, batch: dict[str, Any], noise: Tensor) -> Velocity:
    """The policy's velocity field for one preprocessed ``batch``, in the paper's convention.

    Runs ``predict_action_chunk`` until its first Euler step (the observation prefix is encoded
    and cached once) and keeps lerobot's step function. The returned ``velocity(a, t)`` takes
    ``a`` of shape ``(chunk_size, max_action_dim)`` or ``(1, chunk_size, max_action_dim)`` and
    any paper time ``t``; it is differentiable in ``a`` when grad is enabled.
    """
    capture = _Capture()
    with lerobot_seam(policy, capture, policy_steps(policy)):
        try:
            policy.predict_action_chunk(dict(batch), noise=noise)
        except _Captured:
            pass
    partial = capture.partial
    if partial is None:
        raise RuntimeError(
            f"{type(policy).__name__}.predict_action_chunk never reached LeRobot's RTC hook; "
            "this policy cannot be guided through the seam"
        )
    _check_partial(partial, capture.time)
    return velocity_from_openpi(_timed(partial))


def policy_steps(policy: Any) -> int:
    """The policy's configured Euler step count."""
    return int(getattr(policy.config, steps_attribute(policy.config)))


def _check_partial(partial: Partial, time: float) -> None:
    """The step function must accept a time override, in lerobot's noise-at-one convention."""
    param = inspect.signature(partial).parameters.get("current_timestep")
    if param is None or not isinstance(param.default, Tensor):
        raise RuntimeError(
            "this lerobot version's euler_integrate step function takes no current_timestep; "
            "only posterior guidance (inside the loop) is available, not linear/diffusion"
        )
    if not torch.allclose(param.default.float().cpu(), torch.tensor(time)):
        raise RuntimeError(
            "the policy's loop does not run in lerobot's noise-at-one time convention "
            f"(step time {param.default.flatten()[0].item()} vs RTC time {time}); its velocity "
            "field cannot be exported"
        )


def _timed(partial: Partial) -> Velocity:
    """``v_theirs(x, s)``: the step function evaluated at lerobot time ``s``."""

    def v_theirs(x: Tensor, s: float) -> Tensor:
        single = x.ndim == 2
        xb = x[None] if single else x
        ts = torch.full((xb.shape[0],), float(s), dtype=torch.float32, device=xb.device)
        v = partial(xb, current_timestep=ts)
        return v[0] if single else v

    return v_theirs
