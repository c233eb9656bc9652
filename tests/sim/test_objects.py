"""assistron.sim.objects: a thing on the table is one registered spec.

A new object is defined here in one place -- its spec, and its sub-task's predicate and routine
-- and shows up in the MJCF, the env's ``object_poses``, scene sampling, the goal scene, the
expert's grasp clearance and the state prior's features, without touching any other file.
"""

import subprocess
import sys

import numpy as np
import pytest

from assistron.core.kinematics import top_down
from assistron.errors import ConfigError
from assistron.sim import objects as O
from assistron.sim import scene as S
from assistron.sim import subtasks as ST
from assistron.sim import tasks as T

CUBE_HALF = 0.018


def cube_body(sc):
    geom = (
        f'<geom name="cube" type="box" size="{CUBE_HALF} {CUBE_HALF} {CUBE_HALF}" mass="0.05" '
        'rgba="0.9 0.5 0.1 1" class="object"/>'
    )
    return O.free_body("cube", f"0.3 -0.28 {CUBE_HALF}", geom)


CUBE = O.SceneObject(
    "cube", O.OBJECT, cube_body, footprint=0.03, home=(0.30, -0.28, 0.0), rest_height=CUBE_HALF
)


def cube_in_box(model, data, cfg=None):
    """Toy predicate: the cube's centre inside the box."""
    inner, height = T.box_geometry(model)
    rel = data.xpos[model.body("cube").id] - data.xpos[model.body("box").id]
    return bool(abs(rel[0]) <= inner and abs(rel[1]) <= inner and 0.0 < rel[2] <= height)


def cube_in_box_routine(ex, subtask="cube_in_box"):
    yield from ex.pick(subtask, "cube", ex.clearest_yaw("cube", (0.0, np.pi / 2)))
    yield from ex.place(subtask, ex.pose("box")[0], top_down(ex.grasp_yaw), release_z=0.12)


CUBE_IN_BOX = ST.SubTask(
    "cube_in_box", "put the cube in the box", "cube", cube_in_box, cube_in_box_routine
)


def test_a_new_object_runs_through_scene_env_sampling_and_the_expert():
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.expert import rollout
    from assistron.sim.randomization import goal_layout, sample_layout

    with ST.registered(CUBE_IN_BOX, CUBE):
        assert '<body name="cube"' in S.build_mjcf()
        env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
        obs, info = env.reset(seed=3)
        # its row comes after the other task objects', before the drawer handle
        rows = ("grape", "avocado", "marker", "toothpaste", "cube", "drawer_handle")
        assert env.pose_row_names == rows and obs["object_poses"].shape == (6, 7)
        cube = env.data.xpos[env.model.body("cube").id]
        np.testing.assert_allclose(obs["object_poses"][4, :3], cube, atol=1e-6)
        assert abs(cube[0] - 0.30) <= 0.016 and abs(cube[2] - CUBE_HALF) < 2e-3  # at home
        assert "cube" in sample_layout(3).present and info["success"]["cube_in_box"] is False
        assert goal_layout().object_poses["cube"][0][2] < -0.5  # no goal pose: parked
        np.testing.assert_allclose(CUBE_IN_BOX.reach_point(env.model, env.data), cube)
        # the scripted expert solves its sub-task
        assert rollout(env, ("cube_in_box",), seed=3).success["cube_in_box"]
        env.close()
    assert "cube" not in O.object_names() and "cube_in_box" not in ST.subtask_names()
    assert '"cube"' not in S.build_mjcf()


_REGISTERED_FIRST = """
from assistron.sim import objects
objects.register_object(objects.SceneObject("cube", objects.OBJECT, lambda sc: "", 0.03))
from assistron.policies.state import config, features
print(config.NUM_OBJECTS, config.StatePriorConfig().feature_dim, len(features.FEATURE_NAMES),
      ",".join(features.OBJECT_ROWS))
"""


def test_the_state_priors_counts_come_from_the_registry():
    """Its object count and feature layout are the registry's: an object registered before
    the state prior is imported (as :mod:`assistron.sim.objects` registers the table's) adds
    one object block."""
    from assistron.policies.state.config import NUM_OBJECTS, OBJECT_FEATURE_DIM, StatePriorConfig
    from assistron.policies.state.features import FEATURE_NAMES, OBJECT_ROWS

    assert OBJECT_ROWS == O.state_row_names() and NUM_OBJECTS == len(OBJECT_ROWS) == 5
    dim = StatePriorConfig().feature_dim
    assert len(FEATURE_NAMES) == dim
    run = subprocess.run(
        [sys.executable, "-c", _REGISTERED_FIRST],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    n, new_dim, n_names, rows = run.stdout.split()
    assert (int(n), int(new_dim), int(n_names)) == (6, dim + OBJECT_FEATURE_DIM, int(new_dim))
    assert rows.split(",") == [*OBJECT_ROWS[:4], "cube", "drawer_handle"]


def test_object_errors_name_the_fix():
    with pytest.raises(ConfigError, match="kind must be one of"):
        O.SceneObject("cube", "gadget", cube_body, 0.03)
    with pytest.raises(ConfigError, match=r"footprint \(m\) must be > 0"):
        O.SceneObject("cube", O.OBJECT, cube_body, 0.0)
    with pytest.raises(ConfigError, match="'grape' is already registered"):
        O.register_object(O.SceneObject("grape", O.OBJECT, cube_body, 0.03))
    with pytest.raises(ConfigError, match=r"rows \['drawer_handle'\] are already taken"):
        rows = (("drawer_handle", O.body_pose("knob")),)
        O.register_object(O.SceneObject("knob", O.FIXTURE, cube_body, 0.03, state_rows=rows))
    with pytest.raises(ConfigError, match="no registered object is or holds a body 'cube'"):
        ST.register_subtask(CUBE_IN_BOX)  # its object first
    assert "knob" not in O.object_names() and "cube_in_box" not in ST.subtask_names()


def test_the_table_holds_the_papers_things_in_scene_order():
    assert O.object_names(O.FIXTURE) == ("cabinet", "box", "red_cup", "blue_cup")
    assert O.object_names(O.OBJECT) == ("grape", "avocado", "marker", "toothpaste")
    assert O.object_names(O.DISTRACTOR) == ("distractor0", "distractor1", "distractor2")
    assert O.owner("drawer").name == "cabinet"  # open_drawer's object is a part of the cabinet
    assert S.SceneConfig().fixture_pos == {
        "cabinet": (0.67, 0.33),
        "box": (0.60, -0.33),
        "red_cup": (0.76, 0.08),
        "blue_cup": (0.76, -0.10),
    }
