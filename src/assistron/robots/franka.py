"""``--robot franka:HOST``: a Franka Research 3 (or Panda) through franky-control.

franky-control is a Python binding of libfranka (0.21 bundled) with asynchronous motions: the
robot's 1 kHz control loop runs in franky's own thread, and a new motion replaces the running
one smoothly. Every control tick sends one :class:`franky.JointVelocityMotion` of the filtered
command, asynchronously, lasting ``hold_s`` (two control periods): when commands stop -- a
planner stall, a killed process, a pulled cable -- the motion ends and the arm brakes on its
own. That is the robot-side stale-command watchdog, independent of the planner.

Safety in depth: the loop's :class:`~assistron.safety.SafetyFilter` (limits, workspace box,
watchdog, NaN) sits before every command; franky then rate-limits each motion with the arm's
own velocity / acceleration / jerk limits scaled by the *relative dynamics factor* (default 0.2
here: conservative for first runs; the robot's spec carries the scaled limits, so the safety
filter, and its assistive half speed on top, never asks for more than the arm executes); the
controller's collision thresholds (default 20 Nm / 30 N, franky's) stop the arm with a reflex.
A reflex or control error raises :class:`~assistron.errors.RobotError`: the loop latches its
e-stop and stops; only the person's reset calls ``recover_from_errors``. A lost connection raises
:class:`~assistron.errors.RobotConnectionError`: the run ends, saving its log.

The gripper (Franka Hand) is driven through :class:`franky.Gripper` from a thread of its own (a
grasp or an opening never blocks a tick, even one sent while the last is under way), on the
binarized command (closing above 0.5, as openpi's DROID client does); its width is read by
another background thread. Cameras:
:mod:`assistron.robots.cameras`. ``realtime=enforce`` asks for a real-time kernel (libfranka's
recommendation on a physical arm); ``ignore`` (default) runs without one, with more jitter in the
1 kHz loop that franky owns; ``docs/robots.md`` says when to use which.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from assistron.errors import ConfigError, RobotConnectionError, RobotError
from assistron.interfaces import RobotSpec, RobotStep
from assistron.robot_specs import get_robot_spec

__all__ = ["FrankaOptions", "FrankaRobot", "connect_franka"]

_log = logging.getLogger(__name__)
_ZERO_MOTIONS = 8
"""Zero-velocity motions sent in a row before the arm is left to the controller's hold: 0.5 s,
longer than franky needs to brake from the fastest command the safety filter allows."""
_OPEN_TOLERANCE_M = 0.002  # a hand this close to its open width is open


@dataclass(frozen=True)
class FrankaOptions:
    """The ``?key=value`` options of ``--robot franka:HOST`` (see :mod:`.registry`)."""

    arm: str = "fr3"
    dynamics: float = 0.2
    realtime: str = "ignore"
    gripper: bool = True
    torque: float = 20.0
    force: float = 30.0
    grasp_force: float = 20.0
    gripper_speed: float = 0.1
    camera_age: float = 0.2

    def __post_init__(self) -> None:
        get_robot_spec(self.arm)  # a known arm, or the error lists them
        if not 0 < self.dynamics <= 1:
            raise ConfigError(
                f"dynamics (franky's relative dynamics factor) must be in (0, 1]; "
                f"got {self.dynamics} (0.1-0.2 for first runs)"
            )
        if self.realtime not in ("ignore", "enforce"):
            raise ConfigError(f"realtime must be ignore or enforce; got {self.realtime!r}")
        for name in ("torque", "force", "grasp_force", "gripper_speed", "camera_age"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"franka option {name} must be > 0; got {value}")

    @classmethod
    def parse(cls, options: Mapping[str, str]) -> FrankaOptions:
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ConfigError(f"unknown franka option {unknown[0]!r}; use {', '.join(known)}")
        values: dict[str, Any] = {}
        for key, text in options.items():
            try:
                if key == "gripper":
                    values[key] = {"on": True, "off": False, "1": True, "0": False}[text.lower()]
                elif key in ("arm", "realtime"):
                    values[key] = text
                else:
                    values[key] = float(text)
            except (KeyError, ValueError):
                raise ConfigError(f"franka option {key}={text!r} is not a valid value") from None
        return cls(**values)


def dynamics_spec(spec: RobotSpec, factor: float) -> RobotSpec:
    """``spec`` as the arm moves under franky's relative dynamics ``factor``: franky scales the
    velocity, acceleration and jerk limits of every motion by it, so the loop's safety filter
    (which takes its limits from the robot's spec, then applies its own assistive half speed)
    never commands more than the arm will execute, and the log records what it did."""
    scaled = {
        n: tuple(factor * x for x in getattr(spec, n))
        for n in ("velocity_limits", "acceleration_limits", "jerk_limits")
    }
    return replace(spec, **scaled, description=f"{spec.description}; dynamics factor {factor:g}")


def _franky() -> Any:
    try:
        import franky
    except ImportError as exc:  # pragma: no cover - a dependency of the project
        raise ConfigError(
            f"the franka backend needs franky-control ({exc}): pip install franky-control"
        ) from exc
    return franky


class _Hand:
    """The Franka Hand, off the control thread: its width is read every ``period_s`` by one
    thread (a read takes ~1.5 ms and must never hold up a tick), and the binary open / close
    command runs on another. franky's ``*_async`` gripper calls are not enough: each one first
    joins the previous command's future, so a close sent while an opening is still under way
    (about a second) would block the tick that sent it. Here :meth:`command` only records the
    wanted state; the worker runs the newest one when the running one ends. The last width and
    the last error (of a read or a command) are kept."""

    def __init__(
        self, gripper: Any, options: FrankaOptions, open_width: float, period_s: float = 0.05
    ) -> None:
        self.gripper, self.options, self.open_width = gripper, options, open_width
        self.period_s = period_s
        self.width = float(gripper.width)
        self.read_error: str | None = None
        self.command_error: str | None = None
        self._wanted: bool | None = None  # closed?
        self._done: bool | None = None
        self._wake = threading.Condition()
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=fn, name=name, daemon=True)
            for fn, name in ((self._read, "franka-gripper"), (self._run, "franka-gripper-command"))
        ]
        for t in self._threads:
            t.start()

    def command(self, closed: bool) -> None:
        """Ask for the hand closed (a grasp at any width) or open; never blocks."""
        with self._wake:
            self._wanted = closed
            self._wake.notify()

    @property
    def error(self) -> str | None:
        return self.read_error or self.command_error

    def _read(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.width = float(self.gripper.width)
                self.read_error = None
            except Exception as exc:  # a gripper that went away: report, keep the last width
                self.read_error = f"reading the width: {exc}"

    def _run(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._stop.is_set() or self._wanted != self._done)
                if self._stop.is_set():
                    return
                closed = self._done = self._wanted
            try:
                self._execute(bool(closed))
                self.command_error = None
            except Exception as exc:  # reported as a fault: the loop holds the arm
                self.command_error = f"{'grasp' if closed else 'opening'} failed: {exc}"

    def _execute(self, closed: bool) -> None:
        o, width = self.options, self.open_width
        if closed:  # grasp whatever is between the fingers, at any width (False: nothing held)
            self.gripper.grasp(
                0.0, o.gripper_speed, o.grasp_force, epsilon_inner=width, epsilon_outer=width
            )
        elif self.width < width - _OPEN_TOLERANCE_M:
            # (an opening of a hand already open is not sent: it does nothing, and franky-sim
            # 1.0.4 can settle such a move before it records the command, never answering it)
            self.gripper.move(width, o.gripper_speed)

    def close(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify()
        for t in self._threads:
            t.join(timeout=1.0)


class FrankaRobot:
    """A Franka through franky (see the module docstring). ``cameras``: a
    :class:`~assistron.robots.cameras.CameraSet` or None (no images: Direct without a
    recording)."""

    realtime = True

    def __init__(
        self, host: str, options: FrankaOptions | None = None, cameras: Any = None
    ) -> None:
        self.host, self.options = host, options or FrankaOptions()
        self.spec: RobotSpec = dynamics_spec(
            get_robot_spec(self.options.arm), self.options.dynamics
        )
        self._fr = _franky()
        self.cameras = cameras
        self._robot = self._connect()
        self._hand = self._connect_gripper()
        self._zeros = 0  # consecutive zero-velocity commands
        self._q = np.zeros(self.spec.dof)
        self._dq = np.zeros(self.spec.dof)

    # ---------------------------------------------------------------- connection
    def _connect(self) -> Any:
        fr, o = self._fr, self.options
        rt = fr.RealtimeConfig.Enforce if o.realtime == "enforce" else fr.RealtimeConfig.Ignore
        try:
            robot = fr.Robot(self.host, realtime_config=rt)
            robot.relative_dynamics_factor = o.dynamics
            robot.set_collision_behavior(o.torque, o.force)
        except fr.RealtimeException as exc:
            raise ConfigError(
                f"{exc}: run on a real-time kernel (docs/robots.md) or pass ?realtime=ignore"
            ) from exc
        except fr.IncompatibleVersionException as exc:
            raise ConfigError(
                f"the robot at {self.host} runs a controller this libfranka does not speak "
                f"({exc}); see franky's compatibility table"
            ) from exc
        except (fr.NetworkException, fr.CommandException, fr.ProtocolException) as exc:
            raise RobotConnectionError(
                f"cannot connect to the Franka at {self.host} ({exc}): check the network "
                "(ping it), that FCI is activated in Desk and the brakes are open, or start "
                "franky-sim (`assistron robot sim`) for a simulated arm"
            ) from exc
        if robot.has_errors:
            _log.warning(
                "the Franka at %s reports errors at connect; press reset (START / C) to recover",
                self.host,
            )
        return robot

    def _connect_gripper(self) -> _Hand | None:
        if not self.options.gripper:
            return None
        try:
            return _Hand(self._fr.Gripper(self.host), self.options, self.spec.gripper_width)
        except Exception as exc:
            raise RobotConnectionError(
                f"cannot connect to the Franka Hand at {self.host} ({exc}); pass ?gripper=off "
                "if none is fitted"
            ) from exc

    # ---------------------------------------------------------------- Robot protocol
    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None) -> RobotStep:
        """The arm's state now (it is not moved: home it with Desk or franky first)."""
        return self._step()

    def act(self, command: np.ndarray, hold_s: float) -> RobotStep:
        """Send ``command`` as a motion lasting ``hold_s``. Zero velocity is sent until the arm
        has braked (``_ZERO_MOTIONS`` ticks); after that no motion runs and the controller holds
        the arm where it stopped (no velocity-mode creep while, e.g., the e-stop is latched)."""
        dof = self.spec.dof
        v = np.asarray(command[:dof], dtype=np.float64)
        self._call(self._robot.poll_motion)  # a reflex in the running motion surfaces here
        self._zeros = self._zeros + 1 if not np.any(v) else 0
        # an arm in reflex has stopped itself and starts nothing until it recovers
        if self._zeros <= _ZERO_MOTIONS and not self._call(lambda: self._robot.has_errors):
            ms = max(1, round(1e3 * hold_s))
            motion = self._fr.JointVelocityMotion(v, duration=self._fr.Duration(ms))
            self._call(lambda: self._robot.move(motion, asynchronous=True))
        if self._hand is not None:
            self._hand.command(float(command[dof]) >= 0.5)
        return self._step()

    def hold(self) -> None:
        """Stop now: a zero-velocity motion (franky brakes within the dynamics limits); an arm
        in reflex has stopped itself and takes no motion."""
        if self._call(lambda: self._robot.has_errors):
            return
        zero = self._fr.JointVelocityMotion(
            np.zeros(self.spec.dof), duration=self._fr.Duration(200)
        )
        self._call(lambda: self._robot.move(zero, asynchronous=True))

    def recover(self, attempts: int = 3) -> None:
        """franky's automatic error recovery (the person pressed reset). It reports success
        from the next state the controller sends, so a loaded link may need a second try."""
        for _ in range(attempts):
            if self._call(self._robot.recover_from_errors):
                return
            time.sleep(0.05)
        raise RobotError("automatic error recovery failed: check the arm (Desk) and retry")

    def kinematic_state(self) -> np.ndarray:
        return self._q.copy()

    def close(self) -> None:
        """Stop the arm if it is still there, stop the gripper watch and the cameras; never
        raises (closing after a lost link is normal)."""
        try:
            self.hold()
            # let the zero motion end before the client goes: franky's Robot destructor waits
            # for a running motion's control thread, and was seen to hang right after a kill
            self._robot.join_motion(timeout=1.0)
        except Exception as exc:  # a dead link raises franky's own RuntimeError here
            _log.debug("close: %s", exc)
        if self._hand is not None:
            self._hand.close()
        if self.cameras is not None:
            self.cameras.close()

    # ---------------------------------------------------------------- details
    def _call(self, fn: Any) -> Any:
        """Call franky; its errors become the loop's (a lost link ends the run)."""
        fr = self._fr
        try:
            return fn()
        except fr.NetworkException as exc:
            raise RobotConnectionError(
                f"lost the connection to the Franka at {self.host} ({exc}); the arm's own "
                "watchdog stopped it. Check the network and the controller, then run again"
            ) from exc
        except (fr.ControlException, fr.CommandException, fr.InvalidOperationException) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise RobotError(f"{type(exc).__name__}: {first}") from exc

    def _step(self) -> RobotStep:
        state = self._call(lambda: self._robot.state)
        self._q = np.asarray(state.q, dtype=np.float64)
        self._dq = np.asarray(state.dq, dtype=np.float64)
        obs: dict[str, Any] = {
            "joint_position": self._q.astype(np.float32),
            "joint_velocity": self._dq.astype(np.float32),
            "gripper_position": np.array([self._gripper_closure()], np.float32),
            "robot_time": float(state.time.to_sec()),  # the controller's clock (s)
        }
        faults: tuple[str, ...] = ()
        if self.cameras is not None:
            obs.update(self.cameras.frames())
            faults = self.cameras.faults()
        if self._hand is not None and self._hand.error:
            faults = (*faults, f"gripper: {self._hand.error}")
        return RobotStep(obs, faults=faults)

    def _gripper_closure(self) -> float:
        """0 open .. 1 closed from the measured width (0 with no gripper)."""
        if self._hand is None:
            return 0.0
        return float(np.clip(1.0 - self._hand.width / self.spec.gripper_width, 0.0, 1.0))


def connect_franka(target: str | None, options: Mapping[str, str], context: Any) -> FrankaRobot:
    """The ``franka`` loader of the robot registry: ``franka:HOST?options`` + the system's
    cameras. The cameras the models need must be given."""
    from assistron.robots.cameras import VIEWS, CameraSet, parse_camera

    if not target:
        raise ConfigError(
            "--robot franka needs the arm's address: franka:HOST (e.g. "
            "franka:172.16.0.2, or franka:127.0.0.1 for franky-sim)"
        )
    opts = FrankaOptions.parse(options)
    specs = [parse_camera(c) for c in context.cameras]
    given = {s.view for s in specs}
    if context.render and given != set(VIEWS):
        missing = sorted(set(VIEWS) - given)
        raise ConfigError(
            f"this run needs the {' and '.join(missing)} camera (the policy, the detector or the "
            f"recording read it): add --camera {missing[0]}=opencv:INDEX (or realsense:SERIAL, "
            "zed:INDEX, file:VIDEO.mp4), or --no-record with --method direct"
        )
    cameras = (
        CameraSet(specs, size=context.image_size, max_age_s=opts.camera_age) if specs else None
    )
    try:
        return FrankaRobot(target, opts, cameras)
    except BaseException:
        if cameras is not None:
            cameras.close()
        raise
