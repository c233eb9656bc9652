"""assistron.sim.subtasks: one definition per sub-task, read by env, expert, users, voice, eval.

A new sub-task is defined here in one place -- prompt, phrases, object, predicate, expert
routine, reach point -- and runs through the env's success dict, the scripted expert, the voice
matcher, the experiment harness's evaluation and a simulated user, without touching any other
file.
"""

import numpy as np
import pytest

from assistron.core.kinematics import top_down
from assistron.sim import routines as R
from assistron.sim import subtasks as ST
from assistron.sim import tasks as T


def grape_in_box(model, data, cfg=None):
    """Toy predicate: the grape's centre inside the box (the avocado's geometry)."""
    inner, height = T.box_geometry(model)
    rel = data.xpos[model.body("grape").id] - data.xpos[model.body("box").id]
    return bool(abs(rel[0]) <= inner and abs(rel[1]) <= inner and 0.0 < rel[2] <= height)


def grape_in_box_routine(ex, subtask="grape_in_box"):
    yaw = ex.clearest_yaw("grape", (np.pi / 2, 0.0, np.pi / 3))
    yield from ex.pick(subtask, "grape", yaw)
    yield from ex.place(subtask, ex.pose("box")[0], top_down(ex.grasp_yaw), release_z=0.12)


GRAPE_IN_BOX = ST.SubTask(
    name="grape_in_box",
    prompt="put the grape in the box",
    object="grape",
    predicate=grape_in_box,
    routine=grape_in_box_routine,
    reach_point=lambda model, data: data.xpos[model.body("grape").id].copy(),
    user_phrases=("put the grape in the box", "drop the grape into the box"),
)


def test_a_new_subtask_runs_through_env_expert_voice_evaluation_and_a_user(blind_env):
    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, run_episode
    from assistron.sim.expert import rollout
    from assistron.users.profiles import profile
    from assistron.voice.prompts import PromptMatcher

    with ST.registered(GRAPE_IN_BOX):
        # the env reports it, the scripted expert solves it
        result = rollout(blind_env, ("grape_in_box",), seed=3)
        assert result.success.get("grape_in_box")
        # voice matching knows its prompt (and no other sub-task grabbed it)
        assert PromptMatcher().match("drop the grape into the box please").subtask == "grape_in_box"
        # a simulated person drives it with the Direct joystick; the harness scores it
        spec = EpisodeSpec("direct", profile("expert"), 3, ("grape_in_box",), time_limit_s=120)
        episode = run_episode(spec, Models())
        assert episode.success == {"grape_in_box": True} and episode.completed
    assert "grape_in_box" not in ST.subtask_names()  # unregistered after the block


def test_registry_errors_name_the_known_subtasks():
    with pytest.raises(ValueError, match="unknown sub-task 'make_coffee'; use one of open_drawer"):
        ST.get_subtask("make_coffee")
    with pytest.raises(ValueError, match=r"unknown sub-task\(s\) \['x'\]"):
        ST.check_names(["open_drawer", "x"])
    with pytest.raises(ValueError, match="already registered"):
        clash = ST.SubTask(
            "open_drawer",
            "open it",
            "drawer",
            T.open_drawer,
            R.open_drawer_routine,
            lambda m, d: np.zeros(3),
        )
        ST.register_subtask(clash)


def test_partial_success_is_the_share_of_subtasks_done():
    assert ST.partial_success({"a": True, "b": False, "c": True, "d": False, "e": False}) == 0.4
    assert ST.partial_success({}) == 0.0
