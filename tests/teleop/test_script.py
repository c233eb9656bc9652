"""Gamepad scripts (``--device scripted --script FILE``): segments of controls -> frames, through
the real Xbox map."""

import json

import numpy as np
import pytest

from assistron.errors import DataError, MissingFileError
from assistron.teleop.devices import read_command
from assistron.teleop.mapping import DEFAULT_MAP
from assistron.teleop.script import load_script, script_frames


def test_segments_become_one_frame_per_tick(tmp_path):
    script = {
        "hz": 10,
        "segments": [
            {"from": 0.5, "to": 1.0, "left": [0, 1]},
            {"from": 1.2, "to": 1.4, "pressed": ["back"]},
        ],
    }
    path = tmp_path / "s.json"
    path.write_text(json.dumps(script))
    pad = load_script(path)
    cmds = [read_command(pad) for _ in range(16)]
    moving = [i for i, c in enumerate(cmds) if not c.idle]
    assert moving == [5, 6, 7, 8, 9]  # 0.5 .. 1.0 s at 10 Hz
    np.testing.assert_allclose(cmds[5].twist[0], DEFAULT_MAP.max_linear_speed)
    assert [i for i, c in enumerate(cmds) if c.estop] == [12, 13]
    assert all(c.idle and not c.estop for c in cmds[14:])  # after: idle


@pytest.mark.parametrize(
    "script, fix",
    [
        ({"segments": []}, "non-empty list"),
        ({"segments": [{"from": 2, "to": 1}]}, "from < to"),
        ({"segments": [{"from": 0, "to": 1, "left": [2, 0]}]}, "in -1..1"),
        ({"segments": [{"from": 0, "to": 1, "pressed": ["z"]}]}, "unknown button"),
        ({"segments": [{"from": 0, "to": 1, "jump": True}]}, "keys among"),
        ({"hz": 0, "segments": [{"from": 0, "to": 1}]}, "hz must be"),
    ],
)
def test_bad_scripts_name_the_problem(script, fix):
    with pytest.raises(DataError, match=fix):
        script_frames(script)


def test_missing_or_unreadable_script_files(tmp_path):
    with pytest.raises(MissingFileError):
        load_script(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="not a JSON gamepad script"):
        load_script(bad)
