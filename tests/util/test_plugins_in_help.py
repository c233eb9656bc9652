"""Every named plug-in kind is a Registry whose help and errors are generated from its entries:
a toy entry of each kind shows up in the ``--help`` that offers it and in the "unknown" error."""

import argparse
import contextlib

import pytest

import assistron.sim.robot  # noqa: F401  (registers the simulated table's spec)
from assistron.app.cli import build_parser
from assistron.control.blenders import BLENDERS
from assistron.control.methods import METHODS
from assistron.core.action_space import ACTION_SPACES
from assistron.core.robot_specs import ROBOT_SPECS
from assistron.core.vocabulary import VOCABULARY
from assistron.errors import ConfigError
from assistron.experiments.fidelity import FIDELITY_METHODS
from assistron.experiments.sweep import _EXECUTORS
from assistron.policies.registry import _BACKENDS as POLICY_BACKENDS
from assistron.robots.cameras import CAMERAS
from assistron.robots.registry import _BACKENDS as ROBOT_BACKENDS
from assistron.sim.objects import OBJECTS
from assistron.sim.subtasks import SUBTASKS
from assistron.teleop.ik import IK_SOLVERS
from assistron.teleop.person import DEVICES
from assistron.util.registry import Registry

# registry -> the command whose --help offers its entries (None: no flag names them; the
# registry's own help and error are checked)
KINDS = [
    (POLICY_BACKENDS, ("run",)),
    (ROBOT_BACKENDS, ("run",)),
    (CAMERAS, ("run",)),
    (DEVICES, ("run",)),
    (METHODS, ("run",)),
    (IK_SOLVERS, ("run",)),
    (ROBOT_SPECS, ("robot", "info")),
    (_EXECUTORS, ("experiment", "scene-recovery")),
    (SUBTASKS, ("experiment", "scene-recovery")),
    (BLENDERS, ("experiment", "blending")),
    (ACTION_SPACES, None),
    (OBJECTS, None),
    (FIDELITY_METHODS, None),
    (VOCABULARY, None),
]


def _help(argv: tuple[str, ...]) -> str:
    """The ``--help`` text of ``assistron ARGV``, from a parser built now."""
    parser = build_parser()
    for word in argv:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return " ".join(parser.format_help().split())  # argparse wraps lines


def test_every_plug_in_kind_is_listed_here():
    kinds = {r.kind for r in Registry.every()}
    assert {r.kind for r, _ in KINDS} <= kinds
    listed = {r.kind for r, _ in KINDS}
    assert not {k for k in kinds if k not in listed and k not in ("widget", "thing")}, (
        "a new registry: add it to KINDS with the --help that offers it"
    )


@pytest.mark.parametrize(("registry", "argv"), KINDS, ids=[r.kind for r, _ in KINDS])
def test_a_toy_entry_is_in_the_help_and_the_error(registry, argv):
    toy = object()
    registry.add("toy_entry_xyz", toy, "a toy entry of the test")
    try:
        assert "toy_entry_xyz (a toy entry of the test)" in registry.help_text()
        with pytest.raises(ConfigError, match=r"unknown .*; use one of .*toy_entry_xyz"):
            registry.get("no_such_entry")
        assert registry.get("toy_entry_xyz") is toy
        if argv is not None:
            assert "toy_entry_xyz (a toy entry of the test)" in _help(argv)
    finally:
        registry.remove("toy_entry_xyz")
    with contextlib.suppress(ConfigError):
        registry.get("toy_entry_xyz")
        pytest.fail("removed entries are gone")
