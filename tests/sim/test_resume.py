"""The scripted expert resumed from a state half done (DAgger labels, issue 22)."""

import numpy as np
import pytest

from assistron.sim import subtasks as ST
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.sim.expert import solve
from assistron.sim.resume import held_object, resume


@pytest.fixture(scope="module")
def env():
    e = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    yield e
    e.close()


def test_from_a_reset_scene_it_is_the_expert(env):
    env.reset(seed=4)
    first = next(solve(env, "avocado_in_box")).action
    again = next(resume(env, "avocado_in_box")).action
    assert np.allclose(first, again)
    assert held_object(env) is None


def test_with_the_object_in_the_fingers_it_carries_on_instead_of_picking_again(env):
    env.reset(seed=4)
    for step in solve(env, "avocado_in_box"):
        env.step(step.action)
        if step.phase == "lift":
            break
    assert held_object(env) == "avocado"
    steps = resume(env, "avocado_in_box")
    first = next(steps)
    assert first.phase == "lift" and first.action[7] == 1.0  # keeps the grasp
    env.step(first.action)
    for step in steps:
        env.step(step.action)
    assert ST.is_done("avocado_in_box", env.model, env.data)


def test_with_the_drawer_handle_in_the_fingers_it_pulls(env):
    env.reset(seed=4)
    for step in solve(env, "open_drawer"):
        env.step(step.action)
        if step.phase == "pull":
            break
    assert held_object(env) == "drawer"
    phases = []
    for step in resume(env, "open_drawer"):
        phases.append(step.phase)
        env.step(step.action)
    assert phases[0] == "pull" and "approach" not in phases
    assert ST.is_done("open_drawer", env.model, env.data)
