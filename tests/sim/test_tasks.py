"""Predicates checked on hand-placed scenes."""

from __future__ import annotations

import numpy as np
import pytest

from assistron.sim import subtasks as ST
from assistron.sim import tasks as T
from assistron.sim.randomization import goal_layout, sample_layout, yaw_quat


def _place(env, layout, **moves):
    for name, pos in moves.items():
        layout.object_poses[name] = (np.asarray(pos, float), yaw_quat(0.0))
    env.apply_layout(layout)
    return ST.evaluate(env.model, env.data)


def test_goal_scene_satisfies_everything(blind_env):
    blind_env.reset(options={"goal": True})
    success = ST.evaluate(blind_env.model, blind_env.data)
    assert all(success.values())
    assert ST.partial_success(success) == pytest.approx(1.0)


def test_initial_scene_satisfies_nothing(blind_env):
    for seed in range(3):
        _, info = blind_env.reset(seed=seed)
        assert not any(info["success"].values())
        assert info["partial_success"] == 0.0


def test_drawer_threshold(blind_env):
    layout = sample_layout(0)
    layout.drawer_opening = 0.05
    assert not _place(blind_env, layout)["open_drawer"]
    layout.drawer_opening = 0.15
    s = _place(blind_env, layout)
    assert s["open_drawer"] and ST.partial_success(s) == pytest.approx(0.2)


def test_one_open_enough_for_the_drawer_everywhere(blind_env):
    from assistron.policies import paper_regime
    from assistron.sim import resume

    assert T.TaskConfig().drawer_open_threshold == T.DRAWER_OPEN_M  # the score
    assert paper_regime.DRAWER_OPEN_M == T.DRAWER_OPEN_M  # rung (d) waits for it
    assert resume.DRAWER_TARGET_M == paper_regime.DRAWER_TARGET_M == T.DRAWER_PULL_M
    assert T.DRAWER_PULL_M > T.DRAWER_OPEN_M  # a pull aims past open enough
    assert T.task_config(blind_env) is blind_env.config.tasks
    assert T.task_config(object()) == T.TaskConfig()
    layout = sample_layout(0)
    for opening, opens_first in ((T.DRAWER_OPEN_M - 0.005, True), (T.DRAWER_OPEN_M, False)):
        layout.drawer_opening = opening
        _, info = blind_env.reset(options={"layout": layout})
        assert info["success"]["open_drawer"] is not opens_first
        assert _grape_plan_goes_for(blind_env) == ("drawer" if opens_first else "grape")


def _grape_plan_goes_for(env) -> str:
    """What the scripted expert's grape plan grasps first: the drawer handle or the grape."""
    from assistron.sim.expert import solve

    m, d = env.model, env.data
    for step in solve(env, "grape_in_drawer"):
        if step.phase == "grasp":
            break
        env.step(step.action)
    tcp = d.site_xpos[m.site("tcp").id]
    to_handle = np.linalg.norm(d.site_xpos[m.site("handle").id] - tcp)
    to_grape = np.linalg.norm(d.xpos[m.body("grape").id] - tcp)
    return "drawer" if to_handle < to_grape else "grape"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_expert_places_the_grape_from_a_drawer_just_open_enough(blind_env, seed):
    from assistron.sim.expert import solve

    layout = sample_layout(seed)
    layout.drawer_opening = T.DRAWER_OPEN_M
    blind_env.reset(options={"layout": layout})
    for step in solve(blind_env, "grape_in_drawer"):
        blind_env.step(step.action)
    assert T.grape_in_drawer(blind_env.model, blind_env.data)


def test_avocado_in_and_next_to_box(blind_env):
    layout = sample_layout(0)
    box = np.array(layout.fixture_xy["box"])
    assert _place(blind_env, layout, avocado=[*box, 0.04])["avocado_in_box"]
    assert not _place(blind_env, layout, avocado=[box[0], box[1] + 0.15, 0.035])["avocado_in_box"]
    assert not _place(blind_env, layout, avocado=[*box, 0.20])["avocado_in_box"]  # above the rim


@pytest.mark.parametrize(
    ("obj", "cup", "name"),
    [
        ("marker", "red_cup", "marker_in_red_cup"),
        ("toothpaste", "blue_cup", "toothpaste_in_blue_cup"),
    ],
)
def test_object_in_cup(blind_env, obj, cup, name):
    layout = sample_layout(0)
    c = np.array(layout.fixture_xy[cup])
    assert _place(blind_env, layout, **{obj: [*c, 0.06]})[name]
    assert not _place(blind_env, layout, **{obj: [*c, 0.25]})[name]  # hovering above the rim
    other = "blue_cup" if cup == "red_cup" else "red_cup"
    o = np.array(layout.fixture_xy[other])
    assert not _place(blind_env, layout, **{obj: [*o, 0.06]})[name]  # the wrong cup


def test_grape_inside_drawer_volume_only(blind_env):
    goal = goal_layout()
    blind_env.apply_layout(goal)
    assert T.grape_in_drawer(blind_env.model, blind_env.data)
    gx, gy, _ = goal.object_poses["grape"][0]
    goal.object_poses["grape"] = (np.array([gx, gy, 0.25]), yaw_quat(0))
    blind_env.apply_layout(goal)
    assert not T.grape_in_drawer(blind_env.model, blind_env.data)
    goal.object_poses["grape"] = (np.array([gx - 0.2, gy, 0.011]), yaw_quat(0))
    blind_env.apply_layout(goal)
    assert not T.grape_in_drawer(blind_env.model, blind_env.data)


def test_the_registry_holds_the_papers_five_subtasks():
    assert (
        ST.subtask_names()
        == ST.PAPER_SUBTASKS
        == (
            "open_drawer",
            "grape_in_drawer",
            "avocado_in_box",
            "marker_in_red_cup",
            "toothpaste_in_blue_cup",
        )
    )
    assert ST.prompts()["open_drawer"] == "open the drawer"
    for name in ST.subtask_names():
        s = ST.get_subtask(name)
        assert s.prompt in s.user_phrases and s.prompt not in s.train_phrases
        assert not set(s.user_phrases) & set(s.train_phrases)  # users' words stay held out
        assert ST.by_prompt(s.prompt) is s


def test_geometry_read_from_model(blind_env):
    from assistron.sim.scene import SceneConfig

    sc = SceneConfig()
    inner, height = T.box_geometry(blind_env.model)
    assert inner == pytest.approx(sc.box_inner_half, abs=1e-6)
    assert height == pytest.approx(sc.box_height, abs=1e-6)
    radius, cup_h = T.cup_geometry(blind_env.model, "red_cup")
    assert radius == pytest.approx(sc.cup_inner_radius, abs=1e-6)
    assert cup_h == pytest.approx(sc.cup_height, abs=1e-6)
