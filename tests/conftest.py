"""Test-wide set-up: the shared loop doubles in ``tests/loop_helpers.py`` are importable."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
