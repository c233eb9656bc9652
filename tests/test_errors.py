"""User mistakes are :class:`~assistron.errors.UserError`s (the CLI's one-line message, exit 2),
never a bare ``ValueError`` (a traceback): the configuration dataclasses and a list of known
user-facing validators, each fed a clearly bad value."""

from __future__ import annotations

import dataclasses
import importlib
import math
import pkgutil
import typing
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import assistron
from assistron.errors import ConfigError, DataError, UserError

PENDING: set[str] = set()
"""Config classes whose validation still raises a bare ValueError (none left: keep it so)."""


def _config_classes() -> list[type]:
    """Every dataclass named ``*Config`` or ``*Options`` defined in ``assistron``."""
    found: dict[str, type] = {}
    for info in pkgutil.walk_packages(assistron.__path__, "assistron."):
        if info.name.endswith("__main__"):
            continue
        try:
            module = importlib.import_module(info.name)
        except ModuleNotFoundError:  # an optional extra that is not installed
            continue
        for name, obj in vars(module).items():
            if (
                isinstance(obj, type)
                and dataclasses.is_dataclass(obj)
                and obj.__module__ == module.__name__
                and name.endswith(("Config", "Options"))
            ):
                found[f"{obj.__module__}.{name}"] = obj
    return [found[k] for k in sorted(found)]


def _bad_values(kind: Any) -> list[Any]:
    """Clearly bad values for a field of type ``kind`` (none for types we cannot judge)."""
    args = set(typing.get_args(kind))
    if typing.get_origin(kind) is typing.Literal:
        return ["no-such-choice"]
    if kind is float or (float in args and args <= {float, int, type(None)}):
        return [math.nan, -1e12]
    if kind is int or args == {int, type(None)}:
        return [-(10**9)]
    return []


def test_config_dataclasses_reject_bad_values_with_a_user_error():
    """Where a config's validation rejects a bad numeric or choice value, it says so with a
    UserError (a field that accepts the value is not this test's business)."""
    offenders: list[str] = []
    validated: set[str] = set()
    for cls in _config_classes():
        try:
            cls()
        except TypeError:  # required fields: covered by the list below where user-facing
            continue
        hints = typing.get_type_hints(cls)
        for field in dataclasses.fields(cls):
            if not field.init:
                continue
            for bad in _bad_values(hints[field.name]):
                try:
                    cls(**{field.name: bad})
                except UserError:
                    validated.add(cls.__name__)
                except (ValueError, TypeError) as exc:
                    if cls.__name__ not in PENDING:
                        offenders.append(f"{cls.__qualname__}({field.name}={bad!r}): {exc!r}")
    assert not offenders, "raise ConfigError (with the fix) instead:\n" + "\n".join(offenders)
    # the walk reached the configs that validate (it is not vacuous)
    assert {"ArbitrationConfig", "SafetyConfig", "IKConfig", "TrainConfig"} <= validated


def _cases() -> list[tuple[str, Callable[[], object], type[UserError]]]:
    from assistron.control.loop.types import LoopConfig
    from assistron.core.guidance import guidance_weight
    from assistron.core.interfaces import ActionLayout
    from assistron.core.robot_specs import PANDA
    from assistron.experiments import lockstep, smoothness, stats, surveys
    from assistron.sim.env import EnvConfig
    from assistron.users.profiles import UserProfile
    from assistron.voice.tts import synthesize_to_wav

    chunks = [np.zeros((10, 8)), np.zeros((10, 8))]
    return [
        ("ActionLayout horizon", lambda: ActionLayout(horizon=0), ConfigError),
        ("RobotSpec control_hz", lambda: dataclasses.replace(PANDA, control_hz=0.0), ConfigError),
        ("UserProfile speed", lambda: UserProfile(speed_fraction=2.0), ConfigError),
        ("LoopConfig keep_records", lambda: LoopConfig(keep_records=0), ConfigError),
        ("EnvConfig camera size", lambda: EnvConfig(camera_sizes={"wrist": 4}), ConfigError),
        ("guidance max_weight", lambda: guidance_weight(0.5, -1.0), ConfigError),
        ("lockstep group size", lambda: lockstep.groups([], 0), ConfigError),
        ("smoothness jump", lambda: smoothness.chunk_metrics(chunks, jump="x"), ConfigError),
        ("stats correction", lambda: stats.adjust_pvalues([0.1], correction="x"), ConfigError),
        ("stats NaN sample", lambda: stats.pearson([1.0, math.nan, 3.0], [1, 2, 3]), DataError),
        ("survey instrument", lambda: surveys.plot_survey(None, "no-such"), ConfigError),
        ("tts empty text", lambda: synthesize_to_wav("", "out.wav"), ConfigError),
    ]


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c[0])
def test_known_user_facing_validators_raise_user_errors(case):
    _, call, kind = case
    with pytest.raises(kind):
        call()
