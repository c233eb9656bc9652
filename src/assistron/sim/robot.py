"""The simulated table as a :class:`~assistron.core.interfaces.Robot`: ``--robot sim`` (the
default).

:class:`SimRobot` wraps :class:`~assistron.sim.env.SceneRecoveryEnv`: ``act`` steps the physics
one control period with the command (the env clips it to the arm's velocity and position
limits once more) and returns the next observation, the task success and the end reason. The
simulation moves only when commanded (``realtime = False``): a late tick is made up by the
robot-side stand-in of :class:`assistron.assembly.realtime.RealtimeRunner`. :data:`SIM_PANDA` is
the table's arm: the Panda's velocity, acceleration and jerk limits
(:data:`assistron.core.robot_specs.PANDA`), the simulated model's joint ranges, the cell's
workspace box and the scene's own model for IK and forward kinematics (``docs/decisions.md``).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from assistron.core.interfaces import KinematicModel, RobotSpec, RobotStep
from assistron.core.robot_specs import PANDA, register_robot_spec
from assistron.sim import scene


@functools.cache
def scene_kinematics() -> KinematicModel:
    """The scene's own MuJoCo model (compiled once per process; not to be modified)."""
    return KinematicModel(scene.build_model(scene.SceneConfig()), scene.ARM_JOINTS, scene.TCP_SITE)


SIM_PANDA: RobotSpec = register_robot_spec(
    replace(
        PANDA,
        name="sim",
        position_lower=(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -1.6573, -2.8973),
        position_upper=(2.8973, 1.7628, 2.8973, -0.4, 2.8973, 2.1127, 2.8973),
        kinematics=scene_kinematics,
        home=tuple(float(x) for x in scene.HOME_QPOS),
        workspace_lower=scene.WORKSPACE_LOWER,
        workspace_upper=scene.WORKSPACE_UPPER,
        description="the simulated table's Franka (MuJoCo, gymnasium-robotics kitchen_franka)",
    )
)


class SimRobot:
    """The MuJoCo table (``env``: a :class:`~assistron.sim.env.SceneRecoveryEnv`) as a robot."""

    spec: RobotSpec = SIM_PANDA
    realtime = False

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None) -> RobotStep:
        obs, info = self.env.reset(seed=seed, options=dict(options) if options else None)
        return RobotStep(obs, info=info, position_target=self.env.position_target())

    def act(self, command: np.ndarray, hold_s: float) -> RobotStep:
        """One control period of physics with ``command`` (the env holds it for exactly that
        period: ``hold_s`` is the real arm's watchdog, not needed here)."""
        obs, _, terminated, truncated, info = self.env.step(np.asarray(command).astype(np.float32))
        target = self.env.position_target()
        return RobotStep(obs, bool(terminated), bool(truncated), info, position_target=target)

    def restore(self, snap: Any) -> RobotStep:
        """Put the table back in an :class:`~assistron.sim.env.EnvSnapshot` of this episode
        (teacher-forced replay, a frozen start state); the step it observes."""
        obs, info = self.env.restore(snap)
        return RobotStep(obs, info=info, position_target=self.env.position_target())

    def hold(self) -> None:
        """Nothing to do: the simulation moves only when stepped."""

    def recover(self) -> None:
        """Nothing to recover: the simulation raises no reflex errors."""

    def kinematic_state(self) -> np.ndarray:
        """The scene's full ``qpos`` (the kinematic model is the scene model)."""
        return np.asarray(self.env.data.qpos)

    def scene(self) -> tuple[Any, Any]:
        """MuJoCo model and data to show in a viewer."""
        return self.env.model, self.env.data

    def close(self) -> None:
        self.env.close()
