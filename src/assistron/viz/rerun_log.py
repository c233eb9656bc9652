"""Rerun recordings of the shared-autonomy loop (live viewer, gRPC server or ``.rrd`` file).

Everything is logged on the simulation's clock: the timeline ``sim_time`` (seconds, a Rerun
duration) and the sequence ``tick`` (control ticks, ``round(t * control_hz)``).
:meth:`RerunLogger.log_tick` logs per tick the cameras, ``detector/*``, ``mode/*``, ``prompt``,
``status``, ``user/*``, ``command/*``, ``events`` and ``world/*``; :meth:`RerunLogger.log_plan`
(wired to ``loop.on_plan`` by :meth:`attach`) logs each planned chunk as TCP trajectories
``world/plan/vla``, ``world/plan/guided``, ``world/plan/user`` (by MuJoCo forward kinematics on a
scratch ``MjData``, :class:`TcpKinematics`), clearing those that do not apply.
``docs/rerun.md`` has the table of entities, types and rates.
:func:`assistron.viz.replay.replay_episode` turns an ``assistron run`` episode into an ``.rrd``.
"""

from __future__ import annotations

import io
import logging
import os
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assistron.errors import ConfigError, MissingFileError

logger = logging.getLogger(__name__)

SIM_TIME = "sim_time"
TICK = "tick"
#: mode -> the value of the ``mode/code`` track
MODE_CODES = {"auto": 0, "assist": 1, "voice": 2, "stop": 3}
CAMERAS = {"exterior_image": "camera/exterior", "wrist_image": "camera/wrist"}
JOINT_NAMES = [f"joint_{i}" for i in range(1, 8)]
TWIST_NAMES = ["vx", "vy", "vz", "wx", "wy", "wz"]
COMMAND_NAMES = [*(f"{j}_velocity" for j in JOINT_NAMES), "gripper"]
PLAN_COLORS = {
    "world/plan/vla": (70, 130, 255),
    "world/plan/guided": (40, 200, 90),
    "world/plan/user": (255, 150, 30),
}
MAX_PATH_POINTS = 500
#: bodies drawn as labelled points under ``world/objects`` (when attached to a live env)
SCENE_BODIES = {
    "drawer": (190, 130, 80),
    "box": (210, 170, 110),
    "red_cup": (220, 40, 40),
    "blue_cup": (40, 80, 220),
    "grape": (120, 40, 140),
    "avocado": (60, 140, 40),
    "marker": (30, 30, 30),
    "toothpaste": (230, 230, 230),
}


def _rr():
    import rerun as rr

    return rr


def default_blueprint():
    """Cameras on the left, the 3D hand trajectories, prompt and events in the middle, the
    time series (p_it, mode, commands) on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera/exterior", name="exterior"),
                rrb.Spatial2DView(origin="camera/wrist", name="wrist"),
            ),
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world",
                    name="hand trajectories",
                    # behind and left of the robot base (the origin), looking over the table
                    eye_controls=rrb.EyeControls3D(
                        position=[0.05, -0.42, 0.62],
                        look_target=[0.48, 0.0, 0.28],
                        eye_up=[0.0, 0.0, 1.0],
                    ),
                ),
                rrb.TextDocumentView(origin="prompt", name="prompt"),
                rrb.TextLogView(origin="events", name="events"),
                row_shares=[3, 1, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="detector", name="p_it and threshold"),
                rrb.StateTimelineView(origin="mode/state", name="mode"),
                rrb.TimeSeriesView(origin="user/qd", name="user joint velocity (rad/s)"),
                rrb.TimeSeriesView(origin="command/executed", name="executed command"),
            ),
            column_shares=[2, 3, 3],
        ),
        collapse_panels=True,
    )


class TcpKinematics:
    """Forward kinematics of the TCP site on a scratch ``MjData`` (the simulation is never
    touched): ``tcp(q)`` for 7 arm joint positions, ``rollout`` for a chunk of velocities."""

    def __init__(
        self,
        model: Any,
        qpos: np.ndarray | None = None,
        joints: Sequence[str] | None = None,
        site: str | None = None,
    ) -> None:
        import mujoco

        from assistron.sim import scene

        self._mj = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        if qpos is not None:
            self.data.qpos[:] = qpos
        joints = scene.ARM_JOINTS if joints is None else joints
        self.qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints])
        self.site = model.site(scene.TCP_SITE if site is None else site).id

    @classmethod
    def for_scene(cls) -> TcpKinematics:
        """The default MuJoCo table scene's robot (for replays, where no env is running)."""
        from assistron.sim import scene

        return cls(scene.build_model())

    def tcp(self, q: np.ndarray) -> np.ndarray:
        """TCP position (3,) in the world frame for arm joint positions ``q`` (7,) rad."""
        self.data.qpos[self.qadr] = np.asarray(q, dtype=np.float64).reshape(7)
        self._mj.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy()

    def rollout(self, q0: np.ndarray, qd: np.ndarray, dt: float) -> np.ndarray:
        """TCP positions (H + 1, 3): ``q0``, then ``q0 + dt * cumsum(qd)`` for ``qd`` (H, 7)."""
        qd = np.asarray(qd, dtype=np.float64)
        qs = np.asarray(q0, dtype=np.float64).reshape(1, 7) + dt * np.concatenate(
            [np.zeros((1, 7)), np.cumsum(qd[:, :7], axis=0)]
        )
        return np.stack([self.tcp(q) for q in qs])


def _can_spawn() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _rerun_executable() -> str | None:
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.exists() else shutil.which("rerun")


def viewer_command(exe: str, url: str) -> list[str]:
    return [exe, "--connect", url]  # given the URL alone the viewer listens on 9876 itself


def _spawn_viewer(url: str) -> Any:
    """Start the native Rerun viewer on ``url`` (a process of its own); a thread reports it if
    it exits at once (it could not open a window or lacks a GPU feature)."""
    import subprocess
    import threading

    exe = _rerun_executable()
    if exe is None:
        raise MissingFileError(
            "no `rerun` viewer executable found: install rerun-sdk (it ships one) or connect "
            "to a viewer elsewhere"
        )
    proc = subprocess.Popen(
        viewer_command(exe, url), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )

    def watch() -> None:
        try:
            _, err = proc.communicate(timeout=_VIEWER_START_S)
        except subprocess.TimeoutExpired:
            return  # it is up; it outlives nothing but itself
        last = (err or b"").decode(errors="replace").strip().splitlines()[-1:] or ["no message"]
        logger.warning(
            "the Rerun viewer exited at once (status %s: %s); the recording is still "
            "served at %s: rerun --connect %s from a machine with a GPU",
            proc.returncode,
            last[0][-200:],
            url,
            url,
        )

    threading.Thread(target=watch, name="rerun-viewer-watch", daemon=True).start()
    return proc


_VIEWER_START_S = 10.0
"""How long a spawned viewer has to stay up before it counts as started."""


def _record_dict(record: Any) -> dict[str, Any]:
    if hasattr(record, "to_dict"):
        return record.to_dict()
    if isinstance(record, Mapping):
        return dict(record)
    raise TypeError(f"expected a StepRecord or its to_dict() mapping, got {type(record).__name__}")


class RerunLogger:
    """Logs the loop into a Rerun recording stream (see the module docstring for the entities).

    Build one with :meth:`live` (a viewer, or a gRPC server when headless) or :meth:`to_file`
    (an ``.rrd``), then :meth:`attach` it to a loop and call :meth:`log_tick` after every
    ``loop.step()`` (or let :meth:`step` do both). ``kinematics``: a :class:`TcpKinematics`
    for the 3D entities (``attach`` builds one from the env). ``jpeg_quality``: camera images
    as JPEG of this quality (None: raw RGB, ~10x larger).
    """

    def __init__(
        self,
        recording: Any,
        *,
        kinematics: TcpKinematics | None = None,
        control_hz: float = 15.0,
        threshold: float = 0.5,
        jpeg_quality: int | None = 85,
        path_every: int = 15,
    ) -> None:
        if jpeg_quality is not None and not 1 <= int(jpeg_quality) <= 100:
            raise ConfigError(f"jpeg_quality must be 1..100 or None, got {jpeg_quality}")
        if not control_hz > 0:
            raise ConfigError(f"control_hz must be positive, got {control_hz}")
        rr = _rr()
        self.rec = recording
        self.kinematics = kinematics
        self.control_hz = float(control_hz)
        self.threshold = float(threshold)
        self.jpeg_quality = jpeg_quality
        self.path_every = max(1, int(path_every))
        self._loop: Any = None
        self._last_mode: str | None = None
        self._last_prompt: str | None = None
        self._success: dict[str, bool] = {}
        self._path: list[np.ndarray] = []
        self._ticks = 0
        self._warned_no_fk = False
        self._data: Any = None
        self._bodies: list[tuple[str, int]] = []
        self._xpos: np.ndarray | None = None
        self.path: Path | None = None
        self.url: str | None = None
        self.viewer: Any = None  # the spawned native viewer process, if any
        self.rec.set_log_time_enabled(False)  # the sim clock is the time line
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for path, names in (
            ("user/twist", TWIST_NAMES),
            ("user/qd", JOINT_NAMES),
            ("command/decided", COMMAND_NAMES),
            ("command/executed", COMMAND_NAMES),
        ):
            self.rec.log(path, rr.SeriesLines(names=names), static=True)
        self.rec.log(
            "detector/p_it", rr.SeriesLines(names="p_it", colors=(230, 60, 60)), static=True
        )
        self.rec.log(
            "detector/threshold",
            rr.SeriesLines(names="threshold", colors=(150, 150, 150)),
            static=True,
        )
        self.rec.log(
            "mode/code",
            rr.SeriesLines(names="mode (0 auto, 1 assist, 2 voice, 3 stop)"),
            static=True,
        )

    # ----------------------------------------------------------------- constructors
    @classmethod
    def to_file(
        cls,
        path: str | Path,
        application_id: str = "assistron",
        *,
        flush_seconds: float = 2.0,
        **kw: Any,
    ):
        """A logger writing an ``.rrd`` file (open it with ``rerun FILE.rrd``).

        ``flush_seconds``: how long rows are batched into chunks before they are written
        (Rerun's default, 0.2 s, is for live viewers; a chunk has ~0.5 kB of overhead per
        entity, so 2 s makes the non-image part of the file ~3x smaller). A killed process
        loses at most that much of the recording."""
        rr = _rr()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        batching = rr.ChunkBatcherConfig(flush_tick=float(flush_seconds), flush_num_bytes=8 << 20)
        rec = rr.RecordingStream(application_id, batcher_config=batching)
        rec.save(path, default_blueprint=default_blueprint())
        out = cls(rec, **kw)
        out.path = path
        return out

    @classmethod
    def live(
        cls,
        application_id: str = "assistron",
        *,
        connect: str | None = None,
        spawn: bool | None = None,
        serve_port: int = 9876,
        bind_ip: str = "127.0.0.1",
        save: str | Path | None = None,
        **kw: Any,
    ):
        """A logger streaming to a viewer.

        ``connect``: a running viewer's or server's URL (``rerun+http://HOST:9876/proxy``).
        Else the recording is served from this process on ``bind_ip:serve_port`` (see
        :attr:`url`; ``rerun --connect URL`` from any machine with a display) and, when
        ``spawn`` (default: ``DISPLAY``/``WAYLAND_DISPLAY`` is set), a native viewer is started
        on that URL. Serving here rather than letting the viewer host the server means a viewer
        that cannot start (a GPU or driver it lacks, e.g. Mesa's software rasterizer under a
        virtual X server) costs nothing: the run goes on, says so, and still serves. ``save``
        also writes an ``.rrd``.
        """
        rr = _rr()
        rec = rr.RecordingStream(application_id)
        sinks: list[Any] = []
        url, viewer = connect, None
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        else:
            server = rr.GrpcServerSink(bind_ip, serve_port)
            url = server.uri
            sinks.append(server)
        if save is not None:
            Path(save).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(save)))
        try:  # the server is bound before any viewer starts
            rec.set_sinks(*sinks, default_blueprint=default_blueprint())
        except RuntimeError as exc:
            if "Address already in use" not in str(exc):
                raise
            raise ConfigError(
                f"cannot serve the Rerun stream on {bind_ip}:{serve_port}: another process "
                "(an earlier run or a Rerun viewer hosting its own server) listens there; stop "
                "it, or record with --save-rrd alone"
            ) from exc
        if connect is None and (spawn or (spawn is None and _can_spawn() and _rerun_executable())):
            viewer = _spawn_viewer(url)
        elif connect is None:
            logger.info("no display: serving the recording at %s (rerun --connect %s)", url, url)
        out = cls(rec, **kw)
        out.url, out.viewer = url, viewer
        out.path = None if save is None else Path(save)
        return out

    # ----------------------------------------------------------------- wiring
    def attach(
        self, loop: Any, env: Any, joints: Sequence[str] | None = None, site: str | None = None
    ) -> RerunLogger:
        """Log every plan of ``loop`` (``loop.on_plan``, with ``loop.explain_plans = True`` so
        each guided chunk comes with the VLA's own); take the control rate and ``tau_it`` from
        its config and the robot model from ``env`` (anything with ``model`` and ``data``: the
        simulation, or a real arm's mirrored kinematic model with its ``joints`` and TCP
        ``site``) for the 3D entities."""
        self._loop = loop
        cfg = getattr(loop, "config", None)
        if cfg is not None:
            self.control_hz = float(cfg.control_hz)
            self.threshold = float(cfg.arbitration.tau_it)
        base = getattr(env, "unwrapped", env)
        if self.kinematics is None:
            self.kinematics = TcpKinematics(base.model, np.asarray(base.data.qpos), joints, site)
        self._scene(base.model, base.data)
        loop.explain_plans = True

        def on_plan(event: Any) -> None:
            q_now = np.asarray(loop.obs["joint_position"], dtype=np.float64)
            self.log_plan(event, q_now)

        loop.on_plan = on_plan
        return self

    def _scene(self, model: Any, data: Any) -> None:
        """The table (static) and which bodies to draw each tick from the live ``data``."""
        rr = _rr()
        self._data = data
        names = {model.body(i).name: i for i in range(model.nbody)}
        self._bodies = [(n, names[n]) for n in SCENE_BODIES if n in names]
        try:
            g = model.geom("table")
        except KeyError:
            return
        self.rec.log(
            "world/table",
            rr.Boxes3D(centers=[g.pos], half_sizes=[g.size], colors=(120, 110, 95, 90)),
            static=True,
        )

    def step(self, loop: Any | None = None, user_twist: np.ndarray | None = None) -> Any:
        """``loop.step()`` and :meth:`log_tick` of its record and observation; returns it."""
        loop = loop or self._loop
        if loop is None:
            raise RuntimeError("attach(loop, env) first, or pass the loop")
        obs = loop.obs
        if self._data is not None:  # the objects as the cameras saw them, before the step
            self._xpos = np.asarray([self._data.xpos[i] for _, i in self._bodies])
        record = loop.step()
        self.log_tick(record, obs, user_twist)
        return record

    # ----------------------------------------------------------------- logging
    def _set_time(self, t: float) -> int:
        tick = round(float(t) * self.control_hz)
        self.rec.set_time(SIM_TIME, duration=float(t))
        self.rec.set_time(TICK, sequence=tick)
        return tick

    def _image(self, img: np.ndarray):
        rr = _rr()
        img = np.ascontiguousarray(np.asarray(img, dtype=np.uint8))
        if self.jpeg_quality is None:
            return rr.Image(img)
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG", quality=int(self.jpeg_quality))
        return rr.EncodedImage(contents=buf.getvalue(), media_type="image/jpeg")

    def log_tick(
        self,
        record: Any,
        observation: Mapping[str, Any] | None = None,
        user_twist: np.ndarray | Sequence[float] | None = None,
    ) -> None:
        """Log one control tick: ``record`` (a :class:`~assistron.control.loop.StepRecord` or its
        ``to_dict()``), the ``observation`` the loop acted on (cameras, joint positions) and
        the user's raw twist if known."""
        rr = _rr()
        r = _record_dict(record)
        self._set_time(r["t"])
        obs = observation or {}
        for key, entity in CAMERAS.items():
            if obs.get(key) is not None:
                self.rec.log(entity, self._image(obs[key]))
        if r.get("p_it") is not None:
            self.rec.log("detector/p_it", rr.Scalars(float(r["p_it"])))
        self.rec.log("detector/threshold", rr.Scalars(self.threshold))
        mode = str(r["mode"])
        self.rec.log("mode/code", rr.Scalars(float(MODE_CODES.get(mode, -1))))
        if mode != self._last_mode:
            self.rec.log("mode/state", rr.StateChange(state=mode.upper()))
            self.rec.log(
                "events", rr.TextLog(f"mode {mode.upper()}: {r.get('reason', '')}", level="INFO")
            )
            self._last_mode = mode
        prompt = str(r.get("prompt", ""))
        if prompt != self._last_prompt:
            self.rec.log("prompt", rr.TextDocument(prompt))
            self._last_prompt = prompt
        if user_twist is not None:
            self.rec.log("user/twist", rr.Scalars(np.asarray(user_twist, dtype=np.float64)))
        if r.get("user_qd") is not None:
            self.rec.log("user/qd", rr.Scalars(np.asarray(r["user_qd"], dtype=np.float64)))
        self.rec.log("command/decided", rr.Scalars(np.asarray(r["action"], dtype=np.float64)))
        self.rec.log("command/executed", rr.Scalars(np.asarray(r["executed"], dtype=np.float64)))
        for msg in r.get("violations") or ():
            self.rec.log("events", rr.TextLog(f"safety: {msg}", level="WARN"))
        for msg in r.get("events") or ():
            self.rec.log("events", rr.TextLog(str(msg), level="INFO"))
        for name, ok in (r.get("success") or {}).items():
            if ok and not self._success.get(name):
                self.rec.log("events", rr.TextLog(f"sub-task done: {name}", level="INFO"))
            self._success[name] = bool(ok)
        q = obs.get("joint_position")
        if q is not None and self.kinematics is not None:
            tcp = self.kinematics.tcp(np.asarray(q, dtype=np.float64))
            self.rec.log(
                "world/tcp",
                rr.Points3D([tcp], radii=rr.Radius.ui_points(6.0), colors=(240, 240, 240)),
            )
            self._path.append(tcp)
            if len(self._path) % self.path_every == 1 or self.path_every == 1:
                self._log_path()
        if self._data is not None and self._bodies:
            xpos = (
                self._xpos
                if self._xpos is not None
                else np.asarray([self._data.xpos[i] for _, i in self._bodies])
            )
            self._xpos = None
            self.rec.log(
                "world/objects",
                rr.Points3D(
                    xpos,
                    labels=[n for n, _ in self._bodies],
                    radii=rr.Radius.ui_points(5.0),
                    colors=[SCENE_BODIES[n] for n, _ in self._bodies],
                    show_labels=True,
                ),
            )
        self._ticks += 1

    def _log_path(self) -> None:
        if len(self._path) < 2:
            return
        rr = _rr()
        pts = np.asarray(self._path)
        if len(pts) > MAX_PATH_POINTS:
            pts = pts[np.linspace(0, len(pts) - 1, MAX_PATH_POINTS).round().astype(int)]
        self.rec.log(
            "world/tcp_path",
            rr.LineStrips3D([pts], radii=rr.Radius.ui_points(1.5), colors=(200, 200, 200)),
        )

    def log_plan(self, event: Any, q_now: np.ndarray) -> None:
        """Log a planned chunk (a :class:`~assistron.control.loop.PlanEvent`) as TCP trajectories
        from the joint positions ``q_now`` (7,) it was planned at."""
        rr = _rr()
        if self.kinematics is None:
            if not self._warned_no_fk:
                logger.warning(
                    "RerunLogger: no robot model (attach(loop, env) or pass "
                    "kinematics=TcpKinematics(model)); plans are not drawn"
                )
                self._warned_no_fk = True
            return
        self._set_time(event.t)
        dt = 1.0 / self.control_hz
        chunk = np.asarray(event.chunk, dtype=np.float64)
        horizon = len(chunk)
        paths: dict[str, np.ndarray | None] = dict.fromkeys(PLAN_COLORS)
        if event.guidance is None:
            paths["world/plan/vla"] = self.kinematics.rollout(q_now, chunk, dt)
        else:
            paths["world/plan/guided"] = self.kinematics.rollout(q_now, chunk, dt)
            if event.unguided is not None:
                unguided = np.asarray(event.unguided, dtype=np.float64)
                paths["world/plan/vla"] = self.kinematics.rollout(q_now, unguided, dt)
            qd = np.asarray(event.guidance.qd, dtype=np.float64)
            qd = np.broadcast_to(qd, (horizon, 7)) if qd.ndim == 1 else qd[:horizon]
            paths["world/plan/user"] = self.kinematics.rollout(q_now, qd, dt)
        for entity, pts in paths.items():
            if pts is None:
                self.rec.log(entity, rr.Clear(recursive=False))
            else:
                self.rec.log(
                    entity,
                    rr.LineStrips3D(
                        [pts], radii=rr.Radius.ui_points(3.0), colors=PLAN_COLORS[entity]
                    ),
                )

    def log_status(self, line: str) -> None:
        """The person's one-line status (:func:`assistron.app.ui.status`), on the current tick."""
        if line != getattr(self, "_status", None):
            self.rec.log("status", _rr().TextDocument(line))
            self._status = line

    def close(self) -> None:
        """Log the final TCP path and flush (an ``.rrd`` is complete after this)."""
        if self._path:
            self._log_path()
        self.rec.flush(timeout_sec=30.0)  # never hang on a viewer that went away
        self.rec.disconnect()

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
