"""``assistron run``: a person works the arm through the shared-autonomy loop.

Gamepad (or keyboard) + microphone -> the system of :func:`assistron.assembly.system.build_system`
(the robot a ``--robot`` spec names: the simulated table by default, a Franka through franky with
``--camera`` views; the policy a ``--policy`` spec names, the interaction detector, IK, safety,
the loop), a live MuJoCo viewer when a display exists (a real arm's is its kinematic model,
mirrored from its measured joints; headless otherwise), real-time 15 Hz pacing,
a per-step JSON-lines log written as it happens (nothing is lost if the run is killed), and at
the end the episode in the LeRobotDataset layout plus the mode-timeline figure.

Stopping: Ctrl-C, SIGTERM (``kill``, a service manager) and a full disk end the run after the
current tick: the e-stop is latched and zero velocity sent for a few periods before the process
ends (logged), the log and the episode are saved; Ctrl-C exits 0 with the timeline drawn,
SIGTERM 128 + 15; a second Ctrl-C or SIGTERM acts at once. A
robot that is gone (the network, the controller, franky-sim killed) ends the run with a message
naming it, after the tick that found it is logged and the episode saved (exit 2). A
full disk (``ENOSPC``/``EDQUOT`` from the log or the dataset writer) stops the run rather than
going on unrecorded: the log is cut back to its last complete line (every line a whole tick),
the dataset episode in progress is discarded (earlier episodes stay readable), and the run exits
with status 2 and a message naming the fix. SIGKILL cannot be caught: the log then holds every
tick flushed before it; the dataset episode is lost.
"""

from __future__ import annotations

import argparse
import errno
import json
import logging
import os
import signal
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from assistron.assembly.system import Models, SystemConfig
from assistron.control.methods import METHODS
from assistron.errors import RobotConnectionError, UserError
from assistron.policies.registry import policy_help
from assistron.robots.cameras import camera_help
from assistron.robots.registry import robot_help
from assistron.teleop.ik import DEFAULT_IK, IK_SOLVERS
from assistron.teleop.person import DEVICES
from assistron.util.flags import Flag, add_flags, build, flag_values

_log = logging.getLogger("assistron.app.run")
_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
_HOLD_PERIODS = 5  # zero-velocity periods sent before the process ends (SIGTERM, disk full)
RECORDS_KEPT = 900  # the loop's record window (a minute); every tick is in the JSON-lines log


class DiskFullError(UserError):
    """The disk filled up under the run's log or dataset: the run stopped (the message says what
    was kept and what to do)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` command."""
    p = sub.add_parser(
        "run",
        help="drive the arm yourself (gamepad / keyboard): the "
        "simulated table, or a Franka with --robot",
    )
    _person_args(p)
    _system_args(p)
    _output_args(p)
    p.set_defaults(func=_run)


def _person_args(p: argparse.ArgumentParser) -> None:
    """The person: their device, its map and buzz, their voice and first instruction."""
    p.add_argument(
        "--device",
        choices=DEVICES.names(),
        default="gamepad",
        help=DEVICES.help_text(default="gamepad"),
    )
    p.add_argument("--script", type=Path, default=None, help="gamepad script for --device scripted")
    p.add_argument("--gamepad-map", type=Path, default=None, help="TOML remap file")
    p.add_argument(
        "--no-rumble",
        action="store_true",
        help="no gamepad rumble when the detector hands control to you",
    )
    p.add_argument(
        "--asr-model",
        type=Path,
        default=None,
        help="CTranslate2 Whisper folder (default: the model a PyPI package ships)",
    )
    p.add_argument("--no-voice", action="store_true", help="no microphone; use --prompt")
    add_flags(p, SystemConfig, _PERSON_FLAGS)


_PERSON_FLAGS = (Flag("--prompt", "prompt", "instruction at the start", "open the drawer"),)


def _system_flags() -> tuple[Flag, ...]:
    """``assistron run``'s flags that set a :class:`SystemConfig` field (typed by the field);
    their help is generated now, so every registered entry is listed."""
    return (
        Flag("--robot", "robot", robot_help()),
        Flag("--camera", "cameras", camera_help() + " (a real arm's cameras)", metavar="VIEW=SPEC"),
        Flag("--method", "loop.method", METHODS.help_text(default="assistron"), "assistron"),
        Flag("--ik", "ik", IK_SOLVERS.help_text(default=DEFAULT_IK)),
        Flag(
            "--open-loop-steps",
            "loop.open_loop_steps",
            "chunk steps executed before the next plan, sync and async (default: the "
            "policy's, e.g. 8 for DROID's; else 8 sync / 5 async)",
            None,
            also=("loop.schedule.min_execution_steps",),
        ),
        Flag(
            "--execution",
            "loop.execution",
            "async: real-time chunking, the tick never waits for the policy (a worker thread "
            "plans); sync: each re-plan inside its tick",
            "async",
        ),
        Flag(
            "--policy-delay",
            "policy_delay",
            "add this inference delay to every plan (0.1, lognormal:0.1,0.3): "
            "a GPU server's latency, before you have one",
            metavar="SECONDS",
        ),
        Flag(
            "--log-p-it",
            "loop.detector_every_step",
            "run the detector every tick to log p_it (default: only when it can "
            "change the mode, which keeps real time on a loaded machine)",
            False,
        ),
        Flag("--seed", "loop.seed", "scene seed"),
        Flag("--seconds", "time_limit_s", "episode cut (paper: 420 s)"),
    )


def _system_args(p: argparse.ArgumentParser) -> None:
    """The system: the robot and its cameras, the method, the models, how it executes."""
    flags = _system_flags()
    add_flags(p, SystemConfig, flags)
    p.set_defaults(config_flags=(*_PERSON_FLAGS, *flags))  # what system_config reads back
    p.add_argument("--policy", default=None, help=policy_help())
    p.add_argument("--detector", type=Path, default=None, help="interaction-detector weights")
    p.add_argument(
        "--home",
        action="store_true",
        help="a real arm: move to the policy's start pose first (DROID's for DROID policies; "
        "asks before it moves)",
    )
    p.add_argument("--yes", action="store_true", help="with --home: do not ask before moving")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1: fastest beside other work on a small machine)",
    )


def _output_args(p: argparse.ArgumentParser) -> None:
    """What the person sees and what the run keeps: viewer, pacing, dataset, Rerun, folder."""
    p.add_argument("--viewer", choices=("auto", "on", "off"), default="auto")
    p.add_argument("--fast", action="store_true", help="do not pace to real time")
    p.add_argument(
        "--no-record",
        action="store_true",
        help="no LeRobot dataset (cameras render only when a model needs them)",
    )
    p.add_argument(
        "--rerun",
        action="store_true",
        help="stream the episode to a Rerun viewer (spawned when a display exists, "
        "else served on 127.0.0.1:9876 for `rerun --connect`)",
    )
    p.add_argument(
        "--save-rrd",
        action="store_true",
        help="also save the Rerun recording as episode_seed<N>.rrd in --out",
    )
    p.add_argument("--out", type=Path, default=Path("outputs/run"), help="output folder")


def _device(args: argparse.Namespace) -> Any:
    from assistron.teleop.person import make_device

    return make_device(args.device, args.gamepad_map, args.script)


def _voice(args: argparse.Namespace) -> tuple[Any, Any]:
    if args.no_voice or args.method == "direct":
        return None, None
    from assistron.voice.asr import Transcriber
    from assistron.voice.capture import PushToTalkRecorder, find_input_device
    from assistron.voice.errors import VoiceError
    from assistron.voice.models import resolve_asr_model
    from assistron.voice.pipeline import VoicePipeline

    try:
        find_input_device()
        pipeline = VoicePipeline(Transcriber(resolve_asr_model(args.asr_model)))
    except (VoiceError, RuntimeError, OSError, ValueError) as exc:  # ctranslate2: RuntimeError
        _log.warning("voice disabled: %s (the prompt stays %r)", exc, args.prompt)
        return None, None
    return pipeline, PushToTalkRecorder()


def system_config(args: argparse.Namespace) -> SystemConfig:
    """The :class:`SystemConfig` of ``assistron run``'s arguments: the one place that maps them
    (the typed flags by their fields; the models checked now; ``--no-record``: cameras render
    only when a model needs them; the loop keeps a minute of records)."""
    values = flag_values(args, args.config_flags)
    values |= {"loop.keep_records": RECORDS_KEPT, "render": None if args.no_record else True}
    values["models"] = Models.resolve(args.policy, args.detector)
    return build(SystemConfig, values)


def system_config_of(argv: list[str]) -> SystemConfig:
    """The system ``assistron run ARGV`` builds (benchmarks and tests start from it)."""
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    register(sub)
    return system_config(parser.parse_args(["run", *argv]))


def _run(args: argparse.Namespace) -> int:
    import torch

    from assistron.assembly.system import build_system
    from assistron.teleop.person import PersonInput

    torch.set_num_threads(max(1, args.threads))
    config = system_config(args)
    voice, recorder = _voice(args)
    system = build_system(config, lambda env: PersonInput(_device(args), voice, recorder))
    from assistron.app import ui

    if args.home:  # the arm to the policy's start pose, once the person says yes
        from assistron.robots.home import home_system

        home_system(system, yes=args.yes)
    print(ui.key_map(system.user.device), flush=True)  # the person's controls, once at start
    args.out.mkdir(parents=True, exist_ok=True)
    log_path = args.out / f"episode_seed{args.seed}.jsonl"
    system.loop.reset(seed=args.seed)
    warm = system.warm_up()
    if warm is not None:
        _log.warning("the policy or detector failed before the start (%s)", warm)
    _log.info(
        "%s on seed %d; prompt %r; log %s; Ctrl-C to stop",
        args.method,
        args.seed,
        args.prompt,
        log_path,
    )
    writer = None if args.no_record else _episode_writer(args.out / "dataset")
    scene = _Scene(system)
    viewer = _viewer(scene, args.viewer)
    rerun = _rerun(system, scene, args)
    stop, failure, lost = _SignalStop(), None, None
    try:
        display = ui.Display(system.loop, viewer, rerun, _rumble(system.user.device, args), scene)
        _drive(system, args, log_path, writer, display, stop)
    except KeyboardInterrupt:  # a second Ctrl-C, mid-tick: no hold is sent
        _log.warning("stopped at once by a second Ctrl-C; the log is saved")
    except DiskFullError as exc:  # the CLI prints it once the episode is closed
        failure = exc
    except RobotConnectionError as exc:  # logged to the last tick; the episode is kept
        _log.error("%s", exc)
        lost = exc
    finally:
        stop.restore()
        if viewer is not None:
            viewer.close()
        if rerun is not None:
            rerun.close()
        system.close()  # release the renderers, the robot and the device deterministically
        save_failure = _save_episode(writer, system.loop, args, keep=failure is None)
    if failure is not None or save_failure is not None:
        raise failure or save_failure
    if lost is not None:
        _timeline(system.loop, args, log_path)
        raise RobotConnectionError(f"{lost} (the log {log_path} and the episode are saved)")
    if stop.signum == signal.SIGTERM:
        _log.info("stopped by SIGTERM; the arm is held, the log and the episode are saved")
        return 128 + stop.signum
    if stop.signum == signal.SIGINT:  # how a person ends a run: the timeline is drawn too
        _log.info("stopped by Ctrl-C; the arm is held, the log and the episode are saved")
    _timeline(system.loop, args, log_path)
    return 0


_SIGNAL_NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


class _SignalStop:
    """Ctrl-C (SIGINT) and SIGTERM end the run after the current tick, through the same
    clean-up: the arm is held with zero velocity, the log and the episode are saved. A second
    signal acts at once (the previous handlers are back: Ctrl-C then raises
    KeyboardInterrupt)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}

    def _handle(self, signum: int, frame: Any) -> None:
        self.signum = signum
        self.restore()

    def restore(self) -> None:
        for s, previous in self._previous.items():
            signal.signal(s, previous)
        self._previous = {}


def _hold(loop: Any, why: str) -> list[Any]:
    """Latch the e-stop and step the robot a few periods with zero velocity: the process is
    about to end and must not leave the arm on its last command. Returns their records."""
    loop.safety.estop(why)
    return loop.coast(_HOLD_PERIODS, why)


class _TickLog:
    """The per-tick JSON-lines log. A failed write (a full disk) cuts the file back, at
    :meth:`close`, to the end of the last tick that was flushed whole: every line stays a
    complete record."""

    def __init__(self, path: Path) -> None:
        self.path, self.fh = path, path.open("w")
        self.lines = self.size = 0  # complete lines and bytes known to be in the file
        self._pending = [0, 0]
        self.failed = False

    def write(self, rec: Any) -> None:
        line = json.dumps(rec.to_dict()) + "\n"  # ASCII: characters are bytes
        self._pending[0] += 1
        self._pending[1] += len(line)
        self._guard(self.fh.write, line)

    def flush(self) -> None:
        self._guard(self.fh.flush)
        self.lines, self.size = self.lines + self._pending[0], self.size + self._pending[1]
        self._pending = [0, 0]

    def _guard(self, fn: Any, *a: Any) -> None:
        try:
            fn(*a)
        except OSError:
            self.failed = True
            raise

    def close(self) -> None:
        if self.fh.closed:
            return
        try:
            self.fh.close()
        except OSError:
            self.failed = True
        if self.failed:
            os.truncate(self.path, self.size)
        else:
            self.lines += self._pending[0]


def _drive(
    system: Any,
    args: argparse.Namespace,
    log_path: Path,
    writer: Any,
    display: Any,
    stop: _SignalStop | None = None,
) -> None:
    """The control loop paced to 15 Hz (unless ``--fast``; :class:`RealtimeRunner` counts
    missed deadlines and stands in for the robot side when a tick overruns), logging every
    tick as it happens. A full disk raises :class:`DiskFullError` (the log cut back to whole
    ticks)."""
    from assistron.assembly.realtime import RealtimeRunner

    loop = system.loop
    runner = RealtimeRunner(loop, fast=args.fast)
    log = _TickLog(log_path)
    try:
        ticks = round(args.seconds * loop.config.control_hz)
        while loop.ticks < ticks and not loop.done:
            stopping = stop is not None and stop.signum is not None
            obs = loop.obs
            frame = _frame_images(obs) if writer or display.rerun else None  # before the step
            lost = None
            try:
                records = (
                    _hold(loop, f"run stopped by {_SIGNAL_NAMES.get(stop.signum)}")
                    if stopping
                    else runner.tick()
                )
            except RobotConnectionError as exc:  # the tick that found the robot gone is logged
                lost, records = exc, loop.records[-1:]
            for i, rec in enumerate(records):  # robot-side periods repeat the tick's frame
                display.show(rec, obs, frame if i == 0 else None)
            try:
                for rec in records:
                    log.write(rec)
                    if writer is not None:  # robot-side periods of a stall repeat this obs
                        writer.add_frame(_frame(obs, frame, rec))
                log.flush()
            except OSError as exc:
                if exc.errno not in _DISK_FULL:
                    raise
                _hold(loop, "disk full")  # not logged: the disk is full
                what = log_path if log.failed else args.out / "dataset"
                log.close()
                lost = "" if writer is None else "the dataset episode in progress is not saved; "
                raise DiskFullError(
                    f"disk full writing {what} ({exc.strerror}): the run stopped and the arm is "
                    f"held; {log_path} keeps the first {log.lines} ticks, each line complete; "
                    f"{lost}free space and run again"
                ) from exc
            display.sync()
            if lost is not None:
                raise lost
            if stopping:
                break
    finally:
        log.close()
        display.close()
    _log.info("real time: %s", runner.stats.summary())


def _rumble(device: Any, args: argparse.Namespace) -> Any:
    """The device's handover buzz (a gamepad that can rumble), unless ``--no-rumble``."""
    rumble = getattr(device, "rumble", None)
    return None if args.no_rumble or rumble is None else rumble


def _rerun(system: Any, scene: Any, args: argparse.Namespace) -> Any:
    """A Rerun logger attached to the loop (``--rerun`` streams, ``--save-rrd`` saves)."""
    if not (args.rerun or args.save_rrd):
        return None
    from assistron.viz.rerun_log import RerunLogger

    rrd = args.out / f"episode_seed{args.seed}.rrd" if args.save_rrd else None
    log = RerunLogger.live(save=rrd) if args.rerun else RerunLogger.to_file(rrd)
    kin = system.kinematics
    return log.attach(system.loop, scene, joints=kin.joints, site=kin.tcp_site)


class _Scene:
    """What the viewer and Rerun draw: the simulation's own model and data, or a real arm's
    kinematic model with its joints set from each observation (:meth:`update`)."""

    def __init__(self, system: Any) -> None:
        import mujoco
        import numpy as np

        own = getattr(system.robot, "scene", None)
        self.mirrored = own is None
        if own is not None:
            self.model, self.data = own()
            return
        kin = system.kinematics
        self.model, self.data = kin.model, mujoco.MjData(kin.model)
        self._qadr = np.array([kin.model.jnt_qposadr[kin.model.joint(j).id] for j in kin.joints])
        self._mj = mujoco

    def update(self, obs: Mapping[str, Any]) -> None:
        if self.mirrored:
            self.data.qpos[self._qadr] = obs["joint_position"]
            self._mj.mj_kinematics(self.model, self.data)


def _save_episode(
    writer: Any, loop: Any, args: argparse.Namespace, keep: bool = True
) -> DiskFullError | None:
    """Commit the episode (unless ``keep`` is false: after a full disk it may be incomplete)
    and close the writer; a full disk while saving discards it and is returned."""
    if writer is None:
        return None
    failure = None
    if writer.num_buffered_frames and keep:
        extras = {
            "seed": args.seed,
            "method": args.method,
            "final_prompt": loop.prompt,
            "success": loop.info.get("success", {}),
        }
        try:
            index = writer.save_episode(task=args.prompt, extras=extras)
            _log.info("episode %d saved to %s", index, args.out / "dataset")
        except OSError as exc:
            if exc.errno not in _DISK_FULL:
                raise
            failure = DiskFullError(
                f"disk full saving the episode to {args.out / 'dataset'} ({exc.strerror}): it is "
                "not saved (earlier episodes are intact); the log is complete; free space"
            )
    writer.discard_episode()
    writer.close()
    return failure


def _timeline(loop: Any, args: argparse.Namespace, log_path: Path) -> None:
    """The mode timeline of the whole run, read back from the tick log (the loop keeps only
    its latest records)."""
    from assistron.experiments import figures

    t, modes, prompts, p_it = [], [], [], []
    try:
        with log_path.open() as fh:
            for line in fh:
                row = json.loads(line)
                t.append(row["t"])
                modes.append(row["mode"])
                prompts.append(row["prompt"])
                p_it.append(row["p_it"])
    except (OSError, ValueError, KeyError) as exc:  # the log is the record; the figure is extra
        _log.warning("no mode-timeline figure: could not read %s back (%s)", log_path, exc)
        return
    if not t:
        return
    try:
        fig = figures.plot_mode_timeline(
            t,
            modes,
            prompts,
            p_it=p_it if all(p is not None for p in p_it) else None,
            path=args.out / f"mode_timeline_seed{args.seed}.png",
        )
    except OSError as exc:  # the log and the episode are saved; the figure is optional
        if exc.errno not in _DISK_FULL:
            raise
        _log.warning(
            "disk full: no mode-timeline figure (%s); the log and the episode are saved",
            exc.strerror,
        )
        fig = None
    _log.info("success: %s; wrote %s and %s", loop.info.get("success"), log_path, fig)


def _episode_writer(root: Path) -> Any:
    """LeRobotDataset-layout writer for the run, with the loop's p_it and prompt per frame."""
    from assistron import recording as R

    extras = {
        "p_it": R.Feature("float32", (1,)),  # -1: the detector was not evaluated this tick
        "prompt": R.Feature("string", (1,), default=""),
    }
    return R.EpisodeWriter(root, fps=15, features=R.default_features(extras=extras))


def _frame_images(obs: Mapping[str, Any]) -> dict[str, Any]:
    """Both camera frames of ``obs`` (rendered now, before the env steps on)."""
    return {"exterior": obs["exterior_image"], "wrist": obs["wrist_image"]}


def _frame(obs: Mapping[str, Any], images: dict[str, Any], rec: Any) -> dict[str, Any]:
    import numpy as np

    from assistron import recording as R

    state = np.concatenate([obs["joint_position"], obs["gripper_position"]]).astype(np.float32)
    mode = rec.mode.value.upper()
    return {
        R.EXTERIOR_KEY: images["exterior"],
        R.WRIST_KEY: images["wrist"],
        "observation.state": state,
        "action": np.asarray(rec.executed, dtype=np.float32),
        "gripper_state": np.asarray(obs["gripper_position"], dtype=np.float32),
        "control_mode": mode if mode in R.CONTROL_MODES else "EXPERT",
        "p_it": np.float32(-1.0 if rec.p_it is None else rec.p_it),
        "prompt": rec.prompt,
    }


def _viewer(scene: _Scene, mode: str) -> Any:
    if mode == "off" or (mode == "auto" and not os.environ.get("DISPLAY")):
        return None
    from assistron.util.gl import before_gl_context

    before_gl_context()
    try:
        import mujoco.viewer

        return mujoco.viewer.launch_passive(scene.model, scene.data)
    except Exception as exc:  # no GL context, no display: fall back to headless
        _log.warning("no viewer (%s); running headless", exc)
        return None
