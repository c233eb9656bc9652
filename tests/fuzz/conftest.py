"""Shared settings of the parser fuzz tests (hypothesis) and a counter of the inputs they try.

Every test in this folder runs under the ``assistron-fuzz`` profile: ``ASSISTRON_FUZZ_EXAMPLES``
examples (default 200; the checkpoint tests scale it down, see there), no deadline, no example
database (CI runs start fresh). ``benchmarks/fuzz.py`` runs the same properties with many more
examples and adds atheris byte-level fuzzing.
"""

from __future__ import annotations

import os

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

torch.set_num_threads(1)
