"""Faults to inject into a real system, and the system to inject them into: the system
``assistron run`` builds (through :func:`assistron.app.run.system_config_of`) with a scripted
pad, a trace of the simulated arm's measured motion, and injectors (a faulty policy, detector or
recorder around the real one). ``tests/app/test_faults.py`` and ``benchmarks/faults.py`` share
them; the benchmark's scenario table and measurements are its own
(``benchmarks/fault_scenarios.py``, ``benchmarks/fault_measure.py``)."""

from __future__ import annotations

import errno
import time
from typing import Any

import numpy as np

PROMPT = "open the drawer"
"""The prompt of the fault runs."""


# ----------------------------------------------------------------------------- the plant


class PlantTrace:
    """Wraps the env's ``step``: after every physical control period, the arm's measured
    ``max |qvel|`` and joint positions (one entry per loop record)."""

    def __init__(self, env: Any) -> None:
        self.env, self.qvel, self.q = env, [], []
        inner, self._step = env.unwrapped, env.step
        self._vadr, self._qadr = inner._arm_vadr, inner._arm_qadr
        env.step = self.step

    def step(self, action: Any) -> Any:
        out = self._step(action)
        d = self.env.unwrapped.data
        self.qvel.append(float(np.max(np.abs(d.qvel[self._vadr]))))
        self.q.append(d.qpos[self._qadr].tolist())
        return out

    def clear(self) -> None:
        self.qvel.clear()
        self.q.clear()


# ----------------------------------------------------------------------------- building


def run_args(**options: Any) -> list[str]:
    """``assistron run``'s arguments as the fault runs use them (no recording, synchronous
    execution, the fault prompt), then ``options`` as flags: ``log_p_it=True`` ->
    ``--log-p-it``, ``policy="ws://..."`` -> ``--policy ws://...``, ``camera=(A, B)`` ->
    ``--camera A --camera B``."""
    argv = ["--no-record", "--execution", "sync", "--prompt", PROMPT]
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif isinstance(value, (tuple, list)):
            argv += [x for v in value for x in (flag, str(v))]
        elif value not in (False, None):
            argv += [flag, str(value)]
    return argv


def make_system(
    frames: list,
    on_end: str = "idle",
    voice: Any = None,
    recorder: Any = None,
    **options: Any,
) -> Any:
    """The system ``assistron run`` builds (with :func:`run_args` of ``options``), with a
    scripted pad; reset on seed 0."""
    from assistron.app.run import system_config_of
    from assistron.assembly.system import build_system
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.person import PersonInput

    device = ScriptedTeleop(frames, on_end=on_end)
    config = system_config_of(run_args(**options))
    system = build_system(config, lambda env: PersonInput(device, voice, recorder))
    system.loop.reset(seed=0)
    return system


# ----------------------------------------------------------------------------- injectors


class FaultyPolicy:
    """The shipped policy, faulty from its ``at``-th ``plan`` call for ``ticks`` control ticks
    (every call in that window; a stall happens once), then healthy again. ``onset`` is the
    record index of the tick that made the first faulty call."""

    def __init__(
        self, base: Any, loop: Any, kind: str, at: int = 3, ticks: int = 15, stall_s: float = 0.5
    ) -> None:
        self.base, self.loop, self.kind, self.at, self.ticks = base, loop, kind, at, ticks
        self.stall_s, self.calls, self.onset = stall_s, 0, None
        self.layout = base.layout

    def plan(self, request: Any) -> Any:
        self.calls += 1
        now = self.loop.ticks
        if self.onset is None and self.calls == self.at:
            self.onset = now
        once = self.kind == "stall"
        if (
            self.onset is None
            or now >= self.onset + (1 if once else self.ticks)
            or (once and self.calls != self.at)
        ):
            return self.base.plan(request)
        if self.kind == "raise":
            raise RuntimeError("CUDA error: an illegal memory access was encountered")
        if self.kind == "stall":
            time.sleep(self.stall_s)
            return self.base.plan(request)
        chunk = np.array(self.base.plan(request), dtype=float)
        if self.kind == "nan":
            return np.full_like(chunk, np.nan)
        if self.kind == "inf":
            return np.full_like(chunk, np.inf)
        return chunk[:3]  # wrong shape


class FaultyDetector:
    """The shipped detector, raising or returning NaN from its ``at``-th call on."""

    def __init__(self, base: Any, loop: Any, kind: str, at: int = 12) -> None:
        self.base, self.loop, self.kind, self.at = base, loop, kind, at
        self.calls, self.onset = 0, None

    def predict(self, wrist_image: Any, gripper_open: bool) -> float:
        self.calls += 1
        if self.calls < self.at:
            return self.base.predict(wrist_image, gripper_open)
        if self.onset is None:
            self.onset = self.loop.ticks
        if self.kind == "raise":
            raise RuntimeError("CUDA error: device-side assert triggered")
        return float("nan")


class BrokenRecorder:
    """A push-to-talk recorder whose ``update`` raises from its ``at``-th call on (the audio
    stack failing for good: PortAudio errors, a USB microphone gone)."""

    def __init__(self, at: int) -> None:
        self.at, self.calls = at, 0

    def update(self, pressed: bool) -> None:
        self.calls += 1
        if self.calls >= self.at:
            raise OSError(errno.EIO, "PortAudio: Unanticipated host error (input device gone)")
        return None

    def close(self) -> None:
        pass
