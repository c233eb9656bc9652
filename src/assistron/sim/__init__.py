"""MuJoCo scene-recovery world (paper Sec. 5.1 and Appendix "Setup").

Importing this package sets ``MUJOCO_GL=egl`` (unless already set; import it before ``mujoco``)
and registers the Gymnasium id ``assistron/SceneRecovery-v0``.

Modules:
    ``objects``        the things on the table as registered specs (body, poses, footprint, rows)
    ``scene``          MJCF of the table: Franka (gymnasium-robotics) and every registered object
    ``env``            :class:`~assistron.sim.env.SceneRecoveryEnv` / ``EnvConfig`` (Gymnasium API)
    ``subtasks``       the sub-task registry: prompt, phrases, object, predicate, expert routine
    ``tasks``          the sub-tasks' geometric predicates, finger contacts
    ``randomization``  seeded initial scenes, the goal scene, domain-randomization knobs
    ``routines``       the scripted expert's routine for each of the paper's sub-tasks
    ``expert``         privileged scripted expert (differential IK at the ``tcp`` site)
    ``resume``         the scripted expert started from any state (DAgger labels)
    ``recording``      LeRobot-v3-style episode writer/reader
    ``cli``            ``assistron sim render | expert | eval-expert``
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym

ENV_ID = "assistron/SceneRecovery-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="assistron.sim.env:SceneRecoveryEnv")

__all__ = ["ENV_ID"]
