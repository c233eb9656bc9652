"""The benchmark's side of the fault scenarios: the scripted person and :class:`Scenario`, one
row of the fault table. The plant trace, the injectors and the system they go into are shared
with ``tests/app/test_faults.py`` and live in :mod:`assistron.testing.faults`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# ----------------------------------------------------------------------------- the person


def pad(**controls: Any) -> Any:
    from assistron.teleop.mapping import axes_from_controls

    return axes_from_controls(**controls)


def idle(n: int) -> list:
    return [pad()] * n


def push(n: int, y: float = 0.8) -> list:
    return [pad(left=(0.0, y))] * n


# ----------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Scenario:
    """One fault: its name in the table and the JSON, what is injected, and the run
    (``run(tmp, still_qvel) -> result``)."""

    name: str
    description: str
    run: Callable[[Path, float], dict[str, Any]]

    def __call__(self, tmp: Path, still: float) -> dict[str, Any]:
        return self.run(tmp, still)


def by_name(scenarios: tuple[Scenario, ...]) -> dict[str, Scenario]:
    """The table keyed by name (names are unique)."""
    table = {s.name: s for s in scenarios}
    if len(table) != len(scenarios):
        raise ValueError("scenario names must be unique")
    return table
