"""Architecture rules that lint-imports cannot see: every function in ``src/`` reads at once (at
most 80 lines) and no source file grows past 600 lines; tests import the homes of things rather
than entry points."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "assistron"
TESTS = Path(__file__).resolve().parent
SOURCES = sorted(SRC.rglob("*.py"))
MAX_FUNCTION_LINES = 80
MAX_FILE_LINES = 600


def _functions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield node.name, node.end_lineno - node.lineno + 1


def test_every_function_reads_at_once():
    long = [
        f"{path.relative_to(SRC)}: {name} ({n} lines)"
        for path in SOURCES
        for name, n in _functions(path)
        if n > MAX_FUNCTION_LINES
    ]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines (split them): {long}"


def test_no_source_file_is_a_monolith():
    big = [
        f"{path.relative_to(SRC)} ({n} lines)"
        for path in SOURCES
        if (n := len(path.read_text().splitlines())) > MAX_FILE_LINES
    ]
    assert not big, f"files over {MAX_FILE_LINES} lines (make them a package): {big}"


def test_the_guard_sees_all_of_src():
    assert SRC / "control" / "loop" / "core.py" in SOURCES and len(SOURCES) > 100


def test_tests_import_homes_not_entry_points():
    bad = []
    for path in TESTS.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "assistron.app.run":
                if path.name != "test_run.py":
                    bad.append(f"{path.name}: from assistron.app.run import ...")
            if isinstance(node, ast.ImportFrom) and node.module == "assistron.app.cli":
                names = {a.name for a in node.names} - {"main", "build_parser"}
                if names:
                    bad.append(f"{path.name}: from assistron.app.cli import {sorted(names)}")
    assert not bad, bad


def test_the_policy_runtime_contract_covers_every_runtime_module():
    """The runtime/training contract lists the runtime modules of ``assistron.policies`` by name
    (import-linter cannot exclude a subpackage): a new runtime module must join the list."""
    import tomllib

    config = tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())
    (contract,) = [
        c
        for c in config["tool"]["importlinter"]["contracts"]
        if c["name"].startswith("Policies split into runtime and training")
    ]
    listed = set(contract["source_modules"])
    root = SRC / "policies"
    missing = []
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        parts = parts[:-1] if parts[-1] == "__init__" else parts
        if len(parts) > 2 and parts[2] == "training":
            continue
        name = ".".join(parts)
        packages = {".".join(parts[:k]) + ".**" for k in range(3, len(parts))}
        if name not in listed and not packages & listed:
            missing.append(name)
    assert not missing, f"runtime policy modules outside the contract's source_modules: {missing}"
    assert "assistron.policies.training.**" in contract["forbidden_modules"]
