"""Shared settings of the parser fuzz tests (hypothesis) and a counter of the inputs they try.

Every test in this folder runs under the ``assistron-fuzz`` profile: ``ASSISTRON_FUZZ_EXAMPLES``
examples (default 200; the checkpoint tests scale it down, see there), no deadline, no example
database (CI runs start fresh). ``benchmarks/fuzz.py`` runs the same properties with many more
examples and adds atheris byte-level fuzzing.
"""

from __future__ import annotations

import json
import os
import sys
from collections import Counter
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, settings

EXAMPLES = int(os.environ.get("ASSISTRON_FUZZ_EXAMPLES", "200"))

settings.register_profile(
    "assistron-fuzz",
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)


@pytest.fixture(autouse=True)
def _one_torch_thread() -> None:
    torch.set_num_threads(1)


# ------------------------------------------------------------------ counts for benchmarks/fuzz.py

_OUTCOMES: dict[str, dict] = {}


def pytest_runtest_logreport(report) -> None:  # type: ignore[no-untyped-def]
    if report.when == "call" or report.failed:
        _OUTCOMES[report.nodeid] = {
            "outcome": report.outcome,
            "seconds": round(report.duration, 2),
            "failure": str(report.longrepr)[-4000:] if report.failed else None,
        }


def pytest_sessionfinish(session, exitstatus) -> None:  # type: ignore[no-untyped-def]
    """With ``ASSISTRON_FUZZ_REPORT=PATH``: write the inputs each property tried and the outcomes
    (``benchmarks/fuzz.py`` runs this folder with many more examples and reads them)."""
    out = os.environ.get("ASSISTRON_FUZZ_REPORT")
    if not out:
        return
    counts = {}
    for mod in list(sys.modules.values()):
        tried = getattr(mod, "TRIED", None)
        name = Path(getattr(mod, "__file__", None) or "")
        if isinstance(tried, Counter) and name.parent.name == "fuzz":
            counts[name.stem] = dict(tried)
    Path(out).write_text(
        json.dumps(
            {
                "examples": EXAMPLES,
                "exitstatus": int(exitstatus),
                "tried": counts,
                "outcomes": _OUTCOMES,
            },
            indent=1,
        )
    )
