"""Package surface: lazy exports, a CLI import that stays free of torch."""

from __future__ import annotations

import subprocess
import sys

import assistron.detector as detector


def test_lazy_exports_resolve() -> None:
    for name in detector.__all__:
        assert getattr(detector, name) is not None


def test_cli_import_is_light() -> None:
    code = "import sys, assistron.detector.cli; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
