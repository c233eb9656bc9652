"""``assistron.json`` beside a LeRobot checkpoint: what LeRobot's own files do not say.

A LeRobot checkpoint folder holds the model, its config and its processors; none of them says
in which unit its actions are (rad/s, or DROID's 1.0 = 3 rad/s) nor which of Assistron's
cameras feeds which of its views. ``assistron policy import-openpi`` writes this small file, and
``--policy lerobot:DIR`` reads it::

    {"format": "assistron-lerobot/1",
     "action_space": "droid", "speed": 1.0, "fps": 15.0,
     "features": {"cameras": {"exterior_image": "observation.images.base_0_rgb", ...},
                  "state": ["joint_position", "gripper_position"],
                  "state_key": "observation.state", "action_indices": [0, 1, ..., 7]},
     "source": {...}}        # provenance, free-form (the importer records what it read)

A folder without it is a plain LeRobot checkpoint: rad/s, DROID-dataset camera names
(:class:`~assistron.policies.lerobot.policy.ObservationMap`'s defaults). Spec options
(``lerobot:DIR?action_space=droid&speed=0.333``) override the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl

from assistron.core.action_space import (
    DEFAULT_ACTION_SPACE,
    check_speed,
    check_unit,
    get_action_space,
)
from assistron.errors import ConfigError
from assistron.policies.lerobot.policy import ObservationMap
from assistron.util.files import atomic_write_bytes
from assistron.util.options import parse_options

SIDECAR = "assistron.json"
FORMAT = "assistron-lerobot/1"


@dataclass(frozen=True)
class SpecOptions:
    """What ``lerobot:DIR_OR_ID?...`` accepts: ``action_space`` (the model's action unit:
    droid | joint_velocity) and ``speed`` (the factor on it, 0 < f <= 1)."""

    action_space: str | None = None
    speed: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", check_unit(self.action_space, self.speed))


SPEC_OPTIONS = tuple(f.name for f in fields(SpecOptions))
"""What ``lerobot:DIR?...`` accepts."""


@dataclass(frozen=True)
class Sidecar:
    """The contents of ``assistron.json`` (validated; see the module docstring)."""

    action_space: str = DEFAULT_ACTION_SPACE
    speed: float = 1.0
    fps: float = 15.0
    features: ObservationMap = field(default_factory=ObservationMap)
    source: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        get_action_space(self.action_space)
        object.__setattr__(self, "speed", check_speed(self.speed))
        if not (isinstance(self.fps, int | float) and math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"fps must be a positive number of Hz; got {self.fps!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "action_space": self.action_space,
            "speed": self.speed,
            "fps": float(self.fps),
            "features": self.features.to_dict(),
            "source": dict(self.source),
        }


def write_sidecar(folder: str | Path, sidecar: Sidecar) -> Path:
    """``folder/assistron.json``, written atomically."""
    path = Path(folder) / SIDECAR
    text = json.dumps(sidecar.to_dict(), indent=2) + "\n"
    atomic_write_bytes(path, text.encode())
    return path


def read_sidecar(folder: str | Path) -> Sidecar | None:
    """``folder/assistron.json`` validated, or None when the folder has none."""
    path = Path(folder) / SIDECAR
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(
            f"{path} is not readable JSON ({exc}); delete it (the folder is then a plain "
            "LeRobot checkpoint in rad/s) or re-run `assistron policy import-openpi`"
        ) from exc
    known = {"format", "action_space", "speed", "fps", "features", "source"}
    if not isinstance(data, dict) or data.get("format") != FORMAT or set(data) - known:
        raise ConfigError(
            f"{path} is not an {FORMAT!r} file (keys {sorted(known)}); re-run "
            "`assistron policy import-openpi` or delete it"
        )
    source = data.get("source", {})
    if not isinstance(source, dict):
        raise ConfigError(f"{path}: 'source' must be a dict")
    try:
        return Sidecar(
            action_space=data.get("action_space", DEFAULT_ACTION_SPACE),
            speed=data.get("speed", 1.0),
            fps=data.get("fps", 15.0),
            features=ObservationMap.from_dict(data.get("features", {}), str(path)),
            source=source,
        )
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def split_spec(target: str) -> tuple[str, dict[str, Any]]:
    """``DIR_OR_ID[?action_space=NAME&speed=F]`` -> (DIR_OR_ID, validated options).

    Unknown options, repeated options and bad values are ConfigErrors naming the known ones.
    """
    path, sep, query = str(target).partition("?")
    if not sep:
        return path, {}
    try:
        pairs = parse_qsl(query, strict_parsing=True, keep_blank_values=False)
    except ValueError as exc:
        raise ConfigError(
            f"bad options {query!r} in lerobot:{target}: write ?action_space=droid&speed=0.5"
        ) from exc
    names = [k for k, _ in pairs]
    if len(set(names)) != len(names):
        raise ConfigError(f"an option is given twice in lerobot:{target}; give each once")
    parsed = parse_options(SpecOptions, dict(pairs), f"option of lerobot:{target}")
    return path, {k: getattr(parsed, k) for k in names}
