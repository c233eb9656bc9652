"""A gamepad script: what a person does with the pad, over time, as a file (``assistron run
--device scripted --script FILE``): for tests, benchmarks and demonstrations without a person.

The file is JSON::

    {"hz": 15,
     "segments": [
        {"from": 2.0, "to": 4.0, "left": [0, 1]},            # left stick up: +x
        {"from": 4.0, "to": 4.7, "pressed": ["a"]},          # A held: grasp
        {"from": 6.0, "to": 6.2, "pressed": ["back"]},       # BACK: the e-stop
        {"from": 8.0, "to": 8.2, "pressed": ["start"]}],     # START: reset
     "after": "idle"}

Times are seconds of control ticks (a frame per tick, ``hz`` ticks a second); each segment
holds its controls from ``from`` (included) to ``to`` (excluded); ``left`` / ``right`` are stick
deflections (right, up), ``left_trigger`` / ``right_trigger`` travel 0..1, ``pressed`` buttons by
name (:data:`~assistron.teleop.mapping.BUTTON_NAMES`, ``back``, ``start``). Outside segments the
pad is neutral; ``after`` says what happens after the last one (``idle``, ``hold``, ``loop``,
``disconnect``). The frames go through the real Xbox map, like a pad's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from assistron.errors import DataError, MissingFileError
from assistron.teleop.devices import ScriptedTeleop, TeleopFrame
from assistron.teleop.mapping import DEFAULT_MAP, GamepadMap, axes_from_controls

__all__ = ["load_script", "script_frames"]

_SEGMENT_KEYS = {"from", "to", "left", "right", "left_trigger", "right_trigger", "pressed"}


def _controls(seg: Mapping[str, Any], where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for stick in ("left", "right"):
        if stick in seg:
            v = seg[stick]
            if not (isinstance(v, list) and len(v) == 2 and all(_unit(x) for x in v)):
                raise DataError(f"{where}: {stick} must be [right, up] in -1..1; got {v!r}")
            out[stick] = (float(v[0]), float(v[1]))
    for trigger in ("left_trigger", "right_trigger"):
        if trigger in seg:
            if not (_unit(seg[trigger]) and seg[trigger] >= 0):
                raise DataError(f"{where}: {trigger} must be in 0..1; got {seg[trigger]!r}")
            out[trigger] = float(seg[trigger])
    pressed = seg.get("pressed", [])
    if not isinstance(pressed, list) or not all(isinstance(b, str) for b in pressed):
        raise DataError(f"{where}: pressed must be a list of button names")
    out["pressed"] = tuple(pressed)
    return out


def _unit(x: Any) -> bool:
    return (
        isinstance(x, int | float)
        and not isinstance(x, bool)
        and math.isfinite(x)
        and -1.0 <= x <= 1.0
    )


def script_frames(script: Mapping[str, Any], gmap: GamepadMap = DEFAULT_MAP) -> list[TeleopFrame]:
    """The frames of ``script`` (see the module docstring), one per control tick, up to the end
    of its last segment."""
    hz = script.get("hz", 15)
    if not (isinstance(hz, int | float) and hz > 0):
        raise DataError(f"script hz must be a positive number; got {hz!r}")
    segments = script.get("segments")
    if not isinstance(segments, list) or not segments:
        raise DataError("a script needs a non-empty list of segments")
    spans = []
    for k, seg in enumerate(segments):
        where = f"segment {k}"
        if not isinstance(seg, dict) or not set(seg) <= _SEGMENT_KEYS:
            raise DataError(f"{where}: a dict with keys among {sorted(_SEGMENT_KEYS)}")
        start, end = seg.get("from"), seg.get("to")
        if not all(isinstance(t, int | float) for t in (start, end)) or not 0 <= start < end:
            raise DataError(f"{where}: needs 0 <= from < to (seconds)")
        spans.append((round(start * hz), round(end * hz), _controls(seg, where)))
    frames = [TeleopFrame.of(*axes_from_controls(gmap=gmap))] * max(e for _, e, _ in spans)
    for start, end, controls in spans:
        try:
            frame = TeleopFrame.of(*axes_from_controls(gmap=gmap, **controls))
        except KeyError as exc:
            raise DataError(f"script: {exc.args[0]}") from exc
        frames[start:end] = [frame] * (end - start)
    return frames


def load_script(path: str | Path, gmap: GamepadMap = DEFAULT_MAP) -> ScriptedTeleop:
    """The scripted pad of the JSON file ``path``."""
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"no gamepad script at {p} (the format: assistron.teleop.script)")
    try:
        script = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{p} is not a JSON gamepad script ({exc})") from exc
    if not isinstance(script, dict):
        raise DataError(f"{p}: a script is a JSON object with hz, segments, after")
    after = script.get("after", "idle")
    if after not in ("idle", "hold", "loop", "disconnect"):
        raise DataError(f"{p}: after must be idle, hold, loop or disconnect; got {after!r}")
    return ScriptedTeleop(script_frames(script, gmap), gmap=gmap, on_end=after)
