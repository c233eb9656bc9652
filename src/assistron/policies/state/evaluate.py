"""Closed-loop evaluation of the privileged-state prior with the shipped policy's protocol.

:func:`assistron.policies.evaluate.evaluate_policy` shows a policy only
:data:`~assistron.policies.evaluate.POLICY_OBS_KEYS` (cameras and proprioception), which is
right for a VLA; this prior is PRIVILEGED and needs ``object_poses`` too, so
:func:`evaluate_state_prior` adds that key to the tuple for the duration of the run and changes
nothing else (same seeds, time budget, prompts, failure classification).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

PRIVILEGED_KEY = "object_poses"


@contextlib.contextmanager
def privileged_observations() -> Iterator[None]:
    """Let :class:`~assistron.policies.evaluate.PolicyController` pass ``object_poses``."""
    from assistron.policies import evaluate as E

    keys = E.POLICY_OBS_KEYS
    if PRIVILEGED_KEY not in keys:
        E.POLICY_OBS_KEYS = (*keys, PRIVILEGED_KEY)
    try:
        yield
    finally:
        E.POLICY_OBS_KEYS = keys


def evaluate_state_prior(policy: Any, config: Any = None, progress: bool = False) -> Any:
    """:func:`~assistron.policies.evaluate.evaluate_policy` of a privileged-state prior."""
    from assistron.policies.evaluate import evaluate_policy

    with privileged_observations():
        return evaluate_policy(policy, config, progress=progress)
