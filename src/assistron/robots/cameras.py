"""Real cameras for a real arm: ``--camera VIEW=SPEC`` through LeRobot's camera classes.

::

    exterior=opencv:0                  an OpenCV device (index or /dev/videoN), e.g. a webcam
    wrist=realsense:SERIAL             an Intel RealSense (LeRobot's RealSenseCamera; pyrealsense2)
    exterior=zed:0                     a Stereolabs ZED as a UVC device through OpenCV: the left
                                       image of its side-by-side pair, captured at HD720 (the
                                       left eye 1280 x 720, DROID's resolution) unless
                                       ?width=&height= name another ZED mode (ZED_SIZES); not
                                       rectified (that needs the ZED SDK's calibration), where
                                       DROID's models saw the SDK's rectified left image
    wrist=file:PATH.mp4                a video file replayed at its own rate, looping (tests, demos)

Options after ``?``: ``fps``, ``width``, ``height`` (what to ask the device for), ``rotate`` (0,
90, 180, 270; the authors' wrist camera is mounted upside down: 180), and for files ``loop``
(1 / 0) and ``frames`` (stop after N frames: a camera that dies, for fault tests).

Each camera is read asynchronously by LeRobot's own background thread; the loop takes the
newest frame without waiting (``read_latest``). A frame older than ``max_age_s`` (the camera
stalled, was unplugged, or its thread died) is a *fault*: the robot reports it and the loop holds
the arm and says so, as for a stale policy. Frames are converted to RGB (LeRobot's color mode)
and letterboxed to the policy's input size with openpi's ``image_tools.resize_with_pad``, as
openpi's DROID client does on the robot side; views are the policy's (``exterior_image``,
``wrist_image``).

LeRobot is imported by name when a camera is opened (``importlib``): the simulated default must
not pay for it, and an import statement here would put lerobot under the builder for the
import-linter contract that keeps the embedded default free of it.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal
from urllib.parse import parse_qsl

import numpy as np

from assistron.errors import ConfigError, MissingFileError
from assistron.util.options import options_help, parse_options
from assistron.util.registry import Registry

__all__ = [
    "CAMERAS",
    "VIEWS",
    "CameraSet",
    "CameraSpec",
    "camera_help",
    "letterbox",
    "parse_camera",
]

_log = logging.getLogger(__name__)

VIEWS: dict[str, str] = {"exterior": "exterior_image", "wrist": "wrist_image"}
"""``--camera`` view name -> the observation key a policy reads (DROID's two views)."""


@dataclass(frozen=True)
class CameraOptions:
    """The ``?key=value`` options of a ``--camera`` spec: the capture ``fps`` / ``width`` /
    ``height`` (None: the device's), ``rotate`` (degrees), and for ``file`` videos ``loop``
    and ``frames`` (stop after that many; None: never)."""

    fps: int | None = None
    width: int | None = None
    height: int | None = None
    rotate: Literal[0, 90, 180, 270] = 0
    loop: bool = True
    frames: int | None = None


Opener = Callable[["CameraSpec", Any, dict[str, int]], Any]
"""``opener(spec, color_mode, capture_size) -> camera``: a LeRobot camera, not yet connected."""

CAMERAS: Registry[Opener] = Registry("camera kind")
"""Every kind of ``--camera`` device (``KIND:TARGET``), by name."""


def camera_help() -> str:
    """The ``--camera`` help, generated from the registered kinds."""
    return (
        f"VIEW=KIND:TARGET[?K=V&...], VIEW one of {'|'.join(VIEWS)}; {CAMERAS.help_text()}; "
        f"options: {options_help(CameraOptions)} (repeat the flag per camera)"
    )


@dataclass(frozen=True)
class CameraSpec:
    """One ``--camera``: the ``view`` it feeds, the ``kind`` of device, its ``target`` and
    ``options`` (validated in :func:`parse_camera`)."""

    view: str
    kind: str
    target: str
    options: Mapping[str, int] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return VIEWS[self.view]


def parse_camera(text: str) -> CameraSpec:
    """``VIEW=KIND:TARGET[?k=v&...]`` -> :class:`CameraSpec` (errors name the fix)."""
    view, eq, rest = text.partition("=")
    view = view.strip()
    if not eq or view not in VIEWS:
        raise ConfigError(f"--camera {text!r}: write VIEW=SPEC with VIEW one of {list(VIEWS)}")
    kind, colon, rest = rest.partition(":")
    target, _, query = rest.partition("?")
    if not colon or kind not in CAMERAS or not target:
        raise ConfigError(
            f"--camera {text!r}: SPEC must be one of {', '.join(CAMERAS.names())}:TARGET "
            "(e.g. exterior=opencv:0, wrist=file:wrist.mp4)"
        )
    try:
        raw = dict(parse_qsl(query, strict_parsing=bool(query)))
    except ValueError as exc:
        raise ConfigError(f"--camera {text!r}: options are ?key=value&...") from exc
    parsed = parse_options(CameraOptions, raw, f"--camera {text!r} option")
    options = {k: getattr(parsed, k) for k in raw}
    if kind == "file" and not Path(target).is_file():
        raise MissingFileError(f"--camera {text!r}: no video file at {target}")
    return CameraSpec(view, kind, target, options)


def letterbox(image: np.ndarray, size: int) -> np.ndarray:
    """``image`` (H, W, 3) uint8 resized to ``size`` x ``size`` keeping its aspect, padded with
    black: openpi's ``image_tools.resize_with_pad`` (what its DROID client sends), the same
    rule with PIL's bilinear resize (tested equal to openpi_client's; ``openpi-client`` itself
    is not a dependency of the package: its metadata pins numpy < 2)."""
    from PIL import Image

    h, w = image.shape[:2]
    if (h, w) == (size, size):
        return np.ascontiguousarray(image)
    ratio = max(w / size, h / size)
    rw, rh = int(w / ratio), int(h / ratio)
    resized = Image.fromarray(np.ascontiguousarray(image)).resize((rw, rh), Image.BILINEAR)
    out = Image.new(resized.mode, (size, size), 0)
    out.paste(resized, (max(0, int((size - rw) / 2)), max(0, int((size - rh) / 2))))
    return np.asarray(out)


def _lerobot(module: str) -> Any:
    return importlib.import_module(f"lerobot.cameras.{module}")


def _rotation(spec: CameraSpec) -> Any:
    cv2rot = importlib.import_module("lerobot.cameras.configs").Cv2Rotation
    return cv2rot({0: 0, 90: 90, 180: 180, 270: -90}[spec.options.get("rotate", 0)])


def _file_camera_class() -> type:
    """LeRobot's OpenCV camera on a video file, paced to the file's frame rate and looping (its
    own reader reads a file as fast as it decodes and stops at the end)."""
    opencv = _lerobot("opencv.camera_opencv")
    import cv2

    class FileCamera(opencv.OpenCVCamera):
        def __init__(self, config: Any, loop: bool = True, frames: int | None = None) -> None:
            super().__init__(config)
            self._loop, self._frames, self._count, self._next = loop, frames, 0, None

        def _read_from_hardware(self) -> Any:
            if self._frames is not None and self._count >= self._frames:
                raise opencv.DeviceNotConnectedError(f"{self}: stopped after {self._frames} frames")
            rate = self.fps or self.videocapture.get(cv2.CAP_PROP_FPS) or 15.0
            now = time.perf_counter()
            self._next = now if self._next is None else self._next
            time.sleep(max(0.0, self._next - now))
            self._next += 1.0 / rate
            ok, frame = self.videocapture.read()
            if not ok and self._loop:
                self.videocapture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, frame = self.videocapture.read()
            if not ok:
                raise opencv.DeviceNotConnectedError(f"{self}: end of the video")
            self._count += 1
            return frame

    return FileCamera


ZED_SIZES = {"HD2K": (4416, 1242), "HD1080": (3840, 1080), "HD720": (2560, 720), "VGA": (1344, 376)}
"""A ZED's side-by-side UVC modes (both eyes); DROID recorded its ZED 2 cameras at HD720."""


def _realsense(spec: CameraSpec, rgb: Any, size: dict[str, int]) -> Any:
    """LeRobot's RealSense camera; a one-line error naming the install when pyrealsense2 (or
    its libusb) is missing."""
    fix = (
        f"camera {spec.view} (realsense:{spec.target}) needs pyrealsense2: `pip install "
        "pyrealsense2` (wheels for Linux x86_64; scripts/setup.sh installs it) and the "
        "libusb-1.0-0 package"
    )
    if importlib.util.find_spec("pyrealsense2") is None:
        raise ConfigError(fix)
    try:
        rs = _lerobot("realsense")
        importlib.import_module("pyrealsense2")
    except ImportError as exc:  # e.g. libusb-1.0.so.0 missing
        raise ConfigError(f"{fix} ({exc})") from exc
    cfg = rs.RealSenseCameraConfig(spec.target, color_mode=rgb, rotation=_rotation(spec), **size)
    return rs.RealSenseCamera(cfg)


def _capture_size(spec: CameraSpec) -> dict[str, int]:
    """What to ask the device for: ``fps`` / ``width`` / ``height`` as given; a ZED without
    them captures its HD720 side-by-side pair (2560 x 720, the left eye 1280 x 720) at 15 fps."""
    o = spec.options
    size = {k: o[k] for k in ("fps", "width", "height") if k in o}
    if spec.kind == "zed" and "width" not in size and "height" not in size:
        size["width"], size["height"] = ZED_SIZES["HD720"]
    return size


def _opencv_config(spec: CameraSpec, rgb: Any, size: dict[str, int]) -> Any:
    """LeRobot's OpenCV camera config for ``spec``: a device index, a device path or a file."""
    cv = _lerobot("opencv")
    where: int | Path = int(spec.target) if spec.target.isdigit() else Path(spec.target)
    return cv.OpenCVCameraConfig(
        where, color_mode=rgb, rotation=_rotation(spec), warmup_s=0, **size
    )


def _opencv(spec: CameraSpec, rgb: Any, size: dict[str, int]) -> Any:
    """LeRobot's OpenCV camera on a device index or path."""
    return _lerobot("opencv").OpenCVCamera(_opencv_config(spec, rgb, size))


def _file(spec: CameraSpec, rgb: Any, size: dict[str, int]) -> Any:
    """A video file read as a camera, paced to its frame rate (``loop``, ``frames``)."""
    o = spec.options
    cfg = _opencv_config(spec, rgb, size)
    return _file_camera_class()(cfg, loop=bool(o.get("loop", 1)), frames=o.get("frames"))


CAMERAS.add("opencv", _opencv, "opencv:INDEX_OR_DEVICE, a USB / V4L2 camera")
CAMERAS.add("realsense", _realsense, "realsense:SERIAL, an Intel RealSense")
CAMERAS.add("zed", _opencv, "zed:INDEX, a ZED's side-by-side UVC stream, the left eye")
CAMERAS.add("file", _file, "file:VIDEO.mp4, a recorded video, paced and looping")


def open_camera(spec: CameraSpec) -> Any:
    """A LeRobot camera for ``spec``, connected (its reader thread running)."""
    rgb = _lerobot("configs").ColorMode.RGB
    camera = CAMERAS.get(spec.kind)(spec, rgb, _capture_size(spec))
    try:
        camera.connect()
    except (ConnectionError, RuntimeError, ImportError, OSError) as exc:
        raise ConfigError(
            f"camera {spec.view} ({spec.kind}:{spec.target}) did not open: {exc}; check the "
            "device (lerobot-find-cameras opencv|realsense)"
        ) from exc
    return camera


class CameraSet:
    """The arm's cameras, read without blocking: :meth:`frames` gives each view's newest frame,
    RGB, letterboxed to ``size``; a view whose newest frame is older than ``max_age_s`` (or
    whose camera stopped) is reported by :meth:`faults` and keeps its last good frame."""

    def __init__(
        self,
        specs: Sequence[CameraSpec],
        size: int = 224,
        max_age_s: float = 0.2,
        wait_s: float = 5.0,
    ) -> None:
        views = [s.view for s in specs]
        if len(set(views)) != len(views):
            raise ConfigError(f"two --camera flags for the same view: {views}")
        if not max_age_s > 0:
            raise ConfigError("the camera frame age limit must be > 0 s")
        self.specs, self.size, self.max_age_s = tuple(specs), int(size), float(max_age_s)
        self._cameras: dict[str, Any] = {}
        self._last: dict[str, np.ndarray] = {}
        self._faults: list[str] = []
        try:
            for spec in self.specs:
                self._cameras[spec.key] = open_camera(spec)
            self._wait_first(wait_s)
        except BaseException:
            self.close()
            raise

    def _wait_first(self, wait_s: float) -> None:
        deadline = time.monotonic() + wait_s
        for key in self._cameras:
            while key not in self._last:
                self.frames()
                if key in self._last:
                    break
                if time.monotonic() > deadline:
                    raise ConfigError(f"camera {key} gave no frame within {wait_s:g} s")
                time.sleep(0.02)

    def frames(self) -> dict[str, np.ndarray]:
        """Each view's newest frame (see the class docstring); sets :meth:`faults`."""
        self._faults = []
        for key, camera in self._cameras.items():
            try:
                raw = camera.read_latest(max_age_ms=1e3 * self.max_age_s)
            except TimeoutError:  # the newest frame is too old: the camera stalled
                self._faults.append(
                    f"camera {key.removesuffix('_image')}: no new frame for "
                    f"{self.max_age_s:g} s (stalled or unplugged)"
                )
                continue
            except RuntimeError as exc:  # no frame yet, or its reader thread stopped
                _log.debug("camera %s: %s", key, exc)
                self._faults.append(
                    f"camera {key.removesuffix('_image')} gives no frames (stopped or unplugged)"
                )
                continue
            image = np.asarray(raw)
            spec = next(s for s in self.specs if s.key == key)
            if spec.kind == "zed":  # side-by-side stereo: the left eye
                image = image[:, : image.shape[1] // 2]
            self._last[key] = letterbox(image, self.size)
        return dict(self._last)

    def faults(self) -> tuple[str, ...]:
        return tuple(self._faults)

    def close(self) -> None:
        for camera in self._cameras.values():
            try:
                camera.disconnect()
            except Exception as exc:  # a camera already gone must not stop the others closing
                _log.debug("camera disconnect: %s", exc)
        self._cameras.clear()
