"""``--robot franka:HOST``: a Franka Research 3 through franky-control.

franky-control is a Python binding of libfranka (0.21 bundled) whose 1 kHz control loop runs in
franky's own thread inside this process. Every control tick sends one motion of the filtered
command (:mod:`.franka_motion`), asynchronously. A reflex or control error raises
:class:`~assistron.errors.RobotError` (the loop latches its e-stop; only the person's reset calls
``recover_from_errors``); a lost connection raises :class:`~assistron.errors.RobotConnectionError`
(the run ends, saving its log); a state older than ``state_age`` is reported as a fault. The
Franka Hand: :mod:`.franka_hand`; cameras: :mod:`assistron.robots.cameras`; ``realtime=enforce``
or ``ignore`` (default). What stops the arm in each failure (``docs/robots.md`` has the table)
and the layers of safety are in ``docs/decisions.md``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from assistron.core.interfaces import RobotSpec, RobotStep
from assistron.core.robot_specs import get_robot_spec
from assistron.errors import ConfigError, RobotConnectionError, RobotError
from assistron.robots.franka_hand import FrankaHand
from assistron.robots.franka_motion import get_execution
from assistron.robots.franka_options import FrankaOptions, dynamics_spec

__all__ = ["FrankaOptions", "FrankaRobot", "connect_franka", "dynamics_spec"]

_log = logging.getLogger(__name__)
_ZERO_MOTIONS = 8
"""Zero-velocity motions sent in a row before the arm is left to the controller's hold: 0.5 s,
longer than franky needs to brake from the fastest command the safety filter allows."""
HOME_DYNAMICS = 0.5
"""The homing motion's dynamics factor, on top of the arm's (0.5 x 0.2 = 10% of the limits)."""


class FrankaRobot:
    """A Franka through franky (see the module docstring). ``cameras``: a
    :class:`~assistron.robots.cameras.CameraSet` or None (no images: Direct without a
    recording). ``execution``: ``velocity`` or ``position`` (``auto`` options resolve to it
    in :func:`connect_franka`; a FrankaRobot made directly with ``auto`` uses velocity)."""

    realtime = True

    def __init__(
        self,
        host: str,
        options: FrankaOptions | None = None,
        cameras: Any = None,
        execution: str | None = None,
    ) -> None:
        self.host, self.options = host, options or FrankaOptions()
        o = self.options
        self.execution = get_execution(
            execution or (o.execution if o.execution != "auto" else "velocity")
        )
        self.spec: RobotSpec = dynamics_spec(get_robot_spec(o.arm), o.dynamics)
        self._fr = _franky()
        self.cameras = cameras
        self._robot = self._connect()
        self._hand = self._connect_gripper()
        self._zeros = 0  # consecutive zero-velocity commands
        self._q = np.zeros(self.spec.dof)
        self._dq = np.zeros(self.spec.dof)
        self._clock: float | None = None  # the controller's clock, and when it last moved on
        self._clock_moved = time.monotonic()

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

    def _connect_gripper(self) -> FrankaHand | None:
        o = self.options
        if not o.gripper:
            return None
        try:
            gripper = self._fr.Gripper(self.host)
            return FrankaHand(gripper, o, self.spec.gripper_width, homing=o.homing)
        except Exception as exc:
            raise RobotConnectionError(
                f"cannot connect to the Franka Hand at {self.host} ({exc}); pass ?gripper=off "
                "if none is fitted (or ?homing=off to skip its homing)"
            ) from exc

    # ---------------------------------------------------------------- Robot protocol
    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None) -> RobotStep:
        """The arm's state now (it is not moved: :meth:`home` moves it to a start pose)."""
        return self._step()

    def act(self, command: np.ndarray, hold_s: float) -> RobotStep:
        """Send ``command`` as one motion of :attr:`execution`. Zero commands stop the arm
        (``_ZERO_MOTIONS`` ticks of them at most); after that no motion runs and the controller
        holds the arm where it stopped (no velocity-mode creep while, e.g., the e-stop is
        latched)."""
        dof = self.spec.dof
        v = np.asarray(command[:dof], dtype=np.float64)
        self._call(self._robot.poll_motion)  # a reflex in the running motion surfaces here
        self._zeros = self._zeros + 1 if not np.any(v) else 0
        # an arm in reflex has stopped itself and starts nothing until it recovers
        if self._zeros <= _ZERO_MOTIONS and not self._call(lambda: self._robot.has_errors):
            motion = self._motion(v, hold_s)
            if motion is not None:
                self._call(lambda: self._robot.move(motion, asynchronous=True))
        if self._hand is not None:
            self._hand.command(float(command[dof]) >= 0.5)
        return self._step()

    def _motion(self, v: np.ndarray, hold_s: float) -> Any:
        """The motion of command ``v``: a zero velocity is one too (velocity execution, for
        ``_ZERO_MOTIONS`` ticks); a position target's zero is one stop motion, then nothing."""
        ex, fr = self.execution, self._fr
        if ex.name == "velocity":
            return ex.motion(fr, self._q, v, hold_s, self.spec.dt)
        if self._zeros == 0:  # the target from the joints now, as DROID reads them per step
            state = self._call(lambda: self._robot.state)
            base = state.q_d if self.options.target_from == "desired" else state.q
            return ex.motion(fr, np.asarray(base, dtype=np.float64), v, hold_s, self.spec.dt)
        return ex.stop(fr, self.spec.dof) if self._zeros == 1 else None

    def hold(self) -> None:
        """Stop now (franky brakes within the dynamics limits); an arm in reflex has stopped
        itself and takes no motion."""
        if self._call(lambda: self._robot.has_errors):
            return
        stop = self.execution.stop(self._fr, self.spec.dof)
        self._call(lambda: self._robot.move(stop, asynchronous=True))

    def home(self, pose: Sequence[float], dynamics: float = HOME_DYNAMICS) -> np.ndarray:
        """Move to joint positions ``pose`` and wait until there (a position motion at
        ``dynamics`` times the arm's factor); returns the joints reached. Only between runs:
        it is refused while the arm is in reflex."""
        target = np.asarray(pose, dtype=np.float64)
        lo, hi = np.asarray(self.spec.position_lower), np.asarray(self.spec.position_upper)
        if target.shape != (self.spec.dof,) or not np.all((target > lo) & (target < hi)):
            raise ConfigError(
                f"the start pose {np.round(target, 4).tolist()} is not {self.spec.dof} joint "
                f"positions within the {self.spec.name}'s ranges {list(zip(lo, hi, strict=True))}"
            )
        if self._call(lambda: self._robot.has_errors):
            raise RobotError("the arm reports an error: recover it (Desk or reset) before homing")
        motion = self._fr.JointMotion(target, relative_dynamics_factor=dynamics)
        self._call(lambda: self._robot.move(motion))  # blocking: the commanded pose reached
        self._zeros = _ZERO_MOTIONS + 1  # at rest; the next zero command sends nothing
        deadline, q = time.monotonic() + 2.0, target
        while time.monotonic() < deadline:  # the arm itself settles onto it (franky-sim trails)
            q = np.asarray(self._call(lambda: self._robot.state).q, dtype=np.float64)
            if np.max(np.abs(q - target)) < 2e-3:
                break
            time.sleep(0.02)
        return q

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
            # let the stop motion end before the client goes: franky's Robot destructor waits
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
                f"lost the connection to the Franka at {self.host} ({exc}); a physical arm "
                "stops itself when its commands stop (a communication reflex). Check the "
                "network and the controller, then run again"
            ) from exc
        except (fr.ControlException, fr.CommandException, fr.InvalidOperationException) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise RobotError(f"{type(exc).__name__}: {first}") from exc
        except RuntimeError as exc:  # franky re-raises a motion thread's network error so
            if "net" not in str(exc).lower():  # ("Net Exception"); anything else: a fault
                raise RobotError(f"franky: {exc}") from exc
            raise RobotConnectionError(
                f"lost the connection to the Franka at {self.host} ({exc}); a physical arm "
                "stops itself when its commands stop (a communication reflex). Check the "
                "network and the controller, then run again"
            ) from exc

    def _step(self) -> RobotStep:
        state = self._call(lambda: self._robot.state)
        self._q = np.asarray(state.q, dtype=np.float64)
        self._dq = np.asarray(state.dq, dtype=np.float64)
        clock = float(state.time.to_sec())  # the controller's clock (s)
        obs: dict[str, Any] = {
            "joint_position": self._q.astype(np.float32),
            "joint_velocity": self._dq.astype(np.float32),
            "gripper_position": np.array([self._gripper_closure()], np.float32),
            "robot_time": clock,
        }
        faults: tuple[str, ...] = ()
        if self.cameras is not None:
            obs.update(self.cameras.frames())
            faults = self.cameras.faults()
        stale = self._frozen_clock(clock)
        if stale is not None:
            faults = (stale, *faults)
        if self._hand is not None and self._hand.error:
            faults = (*faults, f"gripper: {self._hand.error}")
        # the joints the controller is driving to (franky's q_d), which lead the measured ones
        # on franky-sim by about 0.1 s of motion: the safety filter brakes the farther of the two
        target = np.asarray(state.q_d, dtype=np.float64)
        return RobotStep(obs, faults=faults, position_target=target)

    def _frozen_clock(self, clock: float) -> str | None:
        """A fault when the controller's clock has not moved on for ``state_age`` seconds (a
        controller or link that stalled: the state is franky's last one, not the arm's)."""
        now = time.monotonic()
        if clock != self._clock:
            self._clock, self._clock_moved = clock, now
            return None
        age = now - self._clock_moved
        if age <= self.options.state_age:
            return None
        return (
            f"arm state frozen: the controller's clock has stood at {clock:.3f} s for "
            f"{age:.2f} s (the controller or the link stalled)"
        )

    def _gripper_closure(self) -> float:
        """0 open .. 1 closed from the measured width (0 with no gripper)."""
        return 0.0 if self._hand is None else self._hand.closure()


def _franky() -> Any:
    try:
        import franky
    except ImportError as exc:  # pragma: no cover - a dependency of the project
        raise ConfigError(
            f"the franka backend needs franky-control ({exc}): pip install franky-control"
        ) from exc
    return franky


def connect_franka(target: str | None, options: Mapping[str, str], context: Any) -> FrankaRobot:
    """The ``franka`` loader of the robot registry: ``franka:HOST?options`` + the system's
    cameras; ``?execution=auto`` takes the context's (the policy's action space). The cameras
    the models need must be given."""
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
    execution = opts.execution
    if execution == "auto":
        execution = getattr(context, "execution", None) or "velocity"
    cameras = (
        CameraSet(specs, size=context.image_size, max_age_s=opts.camera_age) if specs else None
    )
    try:
        return FrankaRobot(target, opts, cameras, execution=execution)
    except BaseException:
        if cameras is not None:
            cameras.close()
        raise
