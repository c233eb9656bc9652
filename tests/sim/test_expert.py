"""Scripted expert: short rollouts (the 50-seed measurement lives in benchmarks/sim.py)."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.sim import expert as E


def test_expert_opens_drawer(blind_env):
    result = E.rollout(blind_env, ("open_drawer",), seed=11)
    assert result.success["open_drawer"]
    assert result.termination_reason is None
    assert {"approach", "descend", "grasp", "pull", "release", "retreat"} <= set(result.phases)
    assert result.steps < 400


def test_expert_avocado_into_box_with_contact_events(blind_env):
    blind_env.reset(seed=4)
    touched, events = set(), []
    steps = list()
    for step in E.solve(blind_env, "avocado_in_box"):
        _, _, term, trunc, info = blind_env.step(step.action)
        steps.append(step)
        touched.update(info["contact_started"])
        if info["gripper_event"]:
            events.append(info["gripper_event"])
        assert not (term or trunc)
    for _ in range(8):
        _, _, _, _, info = blind_env.step(np.zeros(8))
    assert info["success"]["avocado_in_box"]
    assert "avocado" in touched
    assert events[:2] == ["open->closed", "closed->open"]
    inter = {s.phase for s in steps if s.interaction}
    assert "grasp" in inter and "approach" not in inter
    assert all(s.action.shape == (8,) and np.isfinite(s.action).all() for s in steps)


def test_unknown_subtask_rejected(blind_env):
    blind_env.reset(seed=0)
    with pytest.raises(ValueError, match="open_drawer"):
        next(E.solve(blind_env, "make_coffee"))


def test_expert_skips_absent_object(blind_env):
    from assistron.sim.randomization import parked_pose, sample_layout

    layout = sample_layout(0)
    layout.object_poses["marker"] = parked_pose("marker")
    blind_env.reset(options={"layout": layout})
    assert list(E.solve(blind_env, "marker_in_red_cup")) == []


def test_expert_works_through_gym_make_wrappers():
    import gymnasium as gym

    from assistron.sim import ENV_ID
    from assistron.sim.env import EnvConfig

    env = gym.make(ENV_ID, config=EnvConfig(render_exterior=False, render_wrist=False))
    result = E.rollout(env, ("open_drawer",), seed=2)
    assert result.success["open_drawer"]
    env.close()


def test_perturbed_expert_hesitates_aborts_and_still_solves_the_drawer():
    import numpy as np

    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.expert import PerturbConfig, perturbed, solve

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    env.reset(seed=3)
    cfg = PerturbConfig(hesitation_prob=0.05, abort_prob=1.0)
    phases, info = [], {}
    for step in perturbed(solve(env, "open_drawer"), cfg, np.random.default_rng(0)):
        _, _, term, trunc, info = env.step(step.action)
        phases.append(step.phase)
        if term or trunc:
            break
    assert "abort" in phases and "hesitate" in phases
    assert phases.index("abort") < phases.index("grasp")  # the near-miss comes before contact
    assert info["success"]["open_drawer"]


def _set_drawer(env, opening: float) -> None:
    import mujoco

    from assistron.sim import objects

    m, d = env.model, env.data
    d.qpos[m.jnt_qposadr[m.joint(objects.DRAWER_JOINT).id]] = opening
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)


@pytest.mark.parametrize("shut_in", ["lift", "transport"])
def test_grape_plan_sets_the_grape_back_down_when_the_drawer_was_shut_meanwhile(blind_env, shut_in):
    from assistron.sim import tasks

    blind_env.reset(seed=0)
    _set_drawer(blind_env, tasks.DRAWER_PULL_M)
    m, d = blind_env.model, blind_env.data
    start = d.xpos[m.body("grape").id].copy()
    phases, shut = [], False
    for step in E.solve(blind_env, "grape_in_drawer"):
        if step.phase == shut_in and not shut:
            _set_drawer(blind_env, 0.0)  # someone else pushes the drawer shut
            shut = True
        if shut:
            phases.append(step.phase)
        blind_env.step(step.action)
    for _ in range(8):
        blind_env.step(np.zeros(8))
    grape = d.xpos[m.body("grape").id]
    assert shut and phases[-2:] == ["retreat", "retreat"] and "release" in phases
    assert np.linalg.norm(grape[:2] - start[:2]) < 0.03 and grape[2] < 0.06  # back on the table
    assert not tasks.grape_in_drawer(m, d)
