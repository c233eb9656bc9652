"""``--camera VIEW=SPEC`` and the camera set: LeRobot's OpenCV camera on a recorded video, frames
letterboxed to the policy's size in RGB, a camera that stops reported as a fault."""

import time

import numpy as np
import pytest

from assistron.errors import ConfigError, MissingFileError
from assistron.robots.cameras import CameraSet, letterbox, parse_camera


def test_camera_specs_parse_and_bad_ones_name_the_fix(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    spec = parse_camera(f"wrist=file:{video}?rotate=180&loop=0")
    assert (spec.view, spec.kind, spec.key, dict(spec.options)) == (
        "wrist",
        "file",
        "wrist_image",
        {"rotate": 180, "loop": 0},
    )
    assert parse_camera("exterior=opencv:0").target == "0"
    cases = [
        ("top=opencv:0", "VIEW one of"),
        ("wrist=gopro:1", "SPEC must be one of"),
        ("wrist=opencv:0?fps=fast", r"fps='fast' is not a valid value \(int\)"),
        ("wrist=opencv:0?iso=1", "option 'iso'"),
        ("wrist=opencv:0?rotate=45", r"rotate='45' is not a valid value \(0\|90\|180\|270\)"),
    ]
    for bad, fix in cases:
        with pytest.raises(ConfigError, match=fix):
            parse_camera(bad)
    with pytest.raises(MissingFileError, match="no video file"):
        parse_camera(f"wrist=file:{tmp_path / 'none.mp4'}")


def test_letterbox_keeps_the_aspect_and_pads_black():
    wide = np.full((90, 160, 3), 200, np.uint8)
    out = letterbox(wide, 224)
    assert out.shape == (224, 224, 3)
    assert out[:20].max() == 0 and out[-20:].max() == 0  # padded above and below
    assert abs(int(out[112, 112, 0]) - 200) <= 1


@pytest.mark.parametrize("shape", [(90, 160), (720, 1280), (376, 672), (224, 224), (300, 100)])
def test_letterbox_is_openpi_s_resize_with_pad(shape):
    """The same pixels as openpi_client's ``image_tools.resize_with_pad`` (a test-only
    dependency: its metadata pins numpy < 2)."""
    image_tools = pytest.importorskip("openpi_client.image_tools")
    image = np.random.default_rng(0).integers(0, 256, (*shape, 3), dtype=np.uint8)
    np.testing.assert_array_equal(
        letterbox(image, 224), image_tools.resize_with_pad(image, 224, 224)
    )


def test_a_missing_pyrealsense2_is_one_line_naming_the_install(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "pyrealsense2" else real(n, *a)
    )
    with pytest.raises(ConfigError, match="needs pyrealsense2: `pip install pyrealsense2`"):
        CameraSet([parse_camera("wrist=realsense:123456789")])


def test_a_zed_captures_its_hd720_pair_and_gives_the_left_eye():
    from assistron.robots.cameras import ZED_SIZES, _capture_size

    assert _capture_size(parse_camera("exterior=zed:0")) == {"width": 2560, "height": 720}
    assert ZED_SIZES["HD720"] == (2560, 720)
    given = _capture_size(parse_camera("exterior=zed:0?width=1344&height=376&fps=30"))
    assert given == {"fps": 30, "width": 1344, "height": 376}
    assert _capture_size(parse_camera("exterior=opencv:0")) == {}


def test_recorded_videos_play_as_cameras_and_a_stopped_one_is_a_fault(recorded_videos):
    specs = [
        parse_camera(f"exterior=file:{recorded_videos['exterior']}"),
        parse_camera(f"wrist=file:{recorded_videos['wrist']}?frames=5"),
    ]
    cameras = CameraSet(specs, size=96, max_age_s=0.2)
    try:
        frames = cameras.frames()
        assert set(frames) == {"exterior_image", "wrist_image"} and not cameras.faults()
        assert frames["exterior_image"].shape == (96, 96, 3) and frames["wrist_image"].std() > 5
        time.sleep(1.0)  # the wrist video stops after 5 frames (an unplugged camera)
        frames = cameras.frames()
        assert cameras.faults() == ("camera wrist gives no frames (stopped or unplugged)",)
        assert "wrist_image" in frames  # its last good frame is kept (the loop holds anyway)
    finally:
        cameras.close()


def test_two_cameras_for_one_view_are_refused(recorded_videos):
    spec = parse_camera(f"wrist=file:{recorded_videos['wrist']}")
    with pytest.raises(ConfigError, match="same view"):
        CameraSet([spec, spec])


def test_adding_a_camera_kind_is_one_registration():
    """A new kind of camera: one ``CAMERAS.add`` with its opener; ``--camera`` parses it, the
    help lists it and :class:`CameraSet` reads it like LeRobot's cameras."""
    from assistron.robots.cameras import CAMERAS, camera_help

    class Flat:  # LeRobot's camera interface: connect, read_latest, disconnect
        def __init__(self, value):
            self.value, self.connected = value, False

        def connect(self):
            self.connected = True

        def read_latest(self, max_age_ms):
            return np.full((48, 64, 3), self.value, np.uint8)

        def disconnect(self):
            self.connected = False

    CAMERAS.add("flat", lambda spec, rgb, size: Flat(int(spec.target)), "flat:VALUE, one grey")
    try:
        assert "flat (flat:VALUE, one grey)" in camera_help()
        cams = CameraSet([parse_camera("wrist=flat:7?fps=30")], size=32)
        try:
            frame = cams.frames()["wrist_image"]
            assert frame.shape == (32, 32, 3) and frame[16, 16, 0] == 7 and not cams.faults()
        finally:
            cams.close()
    finally:
        CAMERAS.remove("flat")
