"""Privileged-state flow-matching prior: rung (c) of the prior-quality ladder.

PRIVILEGED: conditioned on the simulator's object poses (``object_poses``) and the robot's
proprioception, with the sub-task as language (all-MiniLM-L6-v2). An upper bound on the prior,
never a vision-language-action model. Same action layout as the embedded stand-in (15 x 32,
8 executed, zeros in the padded dims), so ``--policy state`` works wherever a policy spec does.

:mod:`.config` (dataclass), :mod:`.features` (forward kinematics + pose features),
:mod:`.model` (network), :mod:`.policy` (processor, policy, checkpoints, the ``state`` backend).
Its demonstrations, training and evaluation are :mod:`assistron.policies.training.state`.
"""

from assistron.policies.state.config import StatePriorConfig, tiny_state_config
from assistron.policies.state.model import StateFeatures, StateFlowModel, count_parameters
from assistron.policies.state.policy import (
    DEFAULT_CHECKPOINT,
    StatePriorPolicy,
    StatePriorProcessor,
    load_backend,
    load_state_checkpoint,
)

__all__ = [
    "DEFAULT_CHECKPOINT",
    "StateFeatures",
    "StateFlowModel",
    "StatePriorConfig",
    "StatePriorPolicy",
    "StatePriorProcessor",
    "count_parameters",
    "load_backend",
    "load_state_checkpoint",
    "tiny_state_config",
]
