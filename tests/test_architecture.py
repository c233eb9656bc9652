"""Architecture rules that lint-imports cannot see: function length where behaviour is decided,
and tests importing the homes of things rather than entry points."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "assistron"
TESTS = Path(__file__).resolve().parent
SHORT = [SRC / "loop.py", SRC / "arbitration.py", *sorted((SRC / "users").glob("*.py"))]


def _functions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield node.name, node.end_lineno - node.lineno + 1


@pytest.mark.parametrize("path", SHORT, ids=lambda p: p.name)
def test_functions_that_decide_behaviour_read_at_once(path):
    long = [(name, n) for name, n in _functions(path) if n > 80]
    assert not long, f"functions over 80 lines in {path.name}: {long}"


def test_tests_import_homes_not_entry_points():
    bad = []
    for path in TESTS.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "assistron.run":
                if path.name != "test_run.py":
                    bad.append(f"{path.name}: from assistron.run import ...")
            if isinstance(node, ast.ImportFrom) and node.module == "assistron.cli":
                names = {a.name for a in node.names} - {"main", "build_parser"}
                if names:
                    bad.append(f"{path.name}: from assistron.cli import {sorted(names)}")
    assert not bad, bad
