"""Closed-loop evaluation of the privileged-state prior with the shipped policy's protocol.

:func:`assistron.policies.training.evaluate.evaluate_policy` shows a policy the cameras and
proprioception, and ``object_poses`` too when the policy is ``privileged`` (this prior is), so
the protocol is the shipped policy's unchanged (same seeds, time budget, prompts, failure
classification).
"""

from __future__ import annotations

from typing import Any


def evaluate_state_prior(policy: Any, config: Any = None, progress: bool = False) -> Any:
    """:func:`~assistron.policies.training.evaluate.evaluate_policy` of a privileged-state prior."""
    from assistron.policies.training.evaluate import evaluate_policy

    if not getattr(policy, "privileged", False):
        raise ValueError("evaluate_state_prior is for the privileged-state prior")
    return evaluate_policy(policy, config, progress=progress)
