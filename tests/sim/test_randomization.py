"""Seeded scenes, the goal scene and the domain-randomization knobs."""

from __future__ import annotations

import numpy as np

from assistron.sim import objects as O
from assistron.sim import scene as S
from assistron.sim.randomization import RandomizationConfig, goal_layout, sample_layout

TASK_OBJECTS = O.object_names(O.OBJECT)


def _poses(layout):
    return np.concatenate([np.concatenate(layout.object_poses[n]) for n in TASK_OBJECTS])


def test_deterministic_per_seed():
    np.testing.assert_array_equal(_poses(sample_layout(5)), _poses(sample_layout(5)))
    assert not np.allclose(_poses(sample_layout(5)), _poses(sample_layout(6)))


def test_default_is_paper_layout_with_small_noise():
    cfg = RandomizationConfig()
    for seed in range(20):
        layout = sample_layout(seed, cfg)
        assert layout.present == TASK_OBJECTS == ("grape", "avocado", "marker", "toothpaste")
        for name in TASK_OBJECTS:
            x, y, _ = O.get_object(name).home
            pos = layout.object_poses[name][0]
            assert abs(pos[0] - x) <= cfg.position_noise + 1e-9
            assert abs(pos[1] - y) <= cfg.position_noise + 1e-9
        assert layout.fixture_xy == S.SceneConfig().fixture_pos


def test_domain_randomization_varies_scene(blind_env):
    cfg = RandomizationConfig.domain_randomized()
    layouts = [sample_layout(s, cfg) for s in range(30)]
    assert any(len(lay.present) < len(TASK_OBJECTS) for lay in layouts)  # object subsets
    distractors = O.object_names(O.DISTRACTOR)
    on_table = [sum(lay.object_poses[d][0][2] > 0 for d in distractors) for lay in layouts]
    assert max(on_table) >= 1
    assert len({lay.fixture_xy["box"] for lay in layouts}) > 1
    blind_env.apply_layout(layouts[0])
    m = blind_env.model
    gid = m.geom("avocado").id
    assert not np.allclose(m.geom_rgba[gid], blind_env._base_rgba[gid])
    cam = m.cam_pos[m.camera(S.EXTERIOR_CAMERA).id]
    assert not np.allclose(cam, blind_env._base_cam_pos[m.camera(S.EXTERIOR_CAMERA).id])
    blind_env.apply_layout(sample_layout(0))  # back to the default appearance
    np.testing.assert_array_equal(m.geom_rgba, blind_env._base_rgba)


def test_goal_layout_is_fixed():
    a, b = goal_layout(), goal_layout()
    np.testing.assert_array_equal(_poses(a), _poses(b))
    assert a.drawer_opening > 0.1


def test_domain_randomization_keeps_drawer_path_clear():
    from assistron.sim.randomization import drawer_sweep

    cfg = RandomizationConfig.domain_randomized()
    for seed in range(40):
        layout = sample_layout(seed, cfg)
        x0, x1, y0, y1 = drawer_sweep(layout.fixture_xy["cabinet"], S.SceneConfig().drawer_travel)
        for name, (pos, _) in layout.object_poses.items():
            if pos[2] < 0:  # parked off the table
                continue
            r = O.get_object(name).footprint
            inside = x0 - r < pos[0] < x1 + r and y0 - r < pos[1] < y1 + r
            assert not inside, (seed, name, pos)


def test_broad_preset_keeps_objects_near_home_without_overlaps():
    cfg = RandomizationConfig.broad()
    subsets, overlaps = set(), 0
    for seed in range(40):
        layout = sample_layout(seed, cfg)
        subsets.add(layout.present)
        for name in layout.present:
            x0, y0, _ = O.get_object(name).home
            pos = layout.object_poses[name][0]
            assert abs(pos[0] - x0) <= cfg.position_noise + 1e-9
            assert abs(pos[1] - y0) <= cfg.position_noise + 1e-9
        for i, a in enumerate(layout.present):
            for b in layout.present[i + 1 :]:
                d = np.linalg.norm(layout.object_poses[a][0][:2] - layout.object_poses[b][0][:2])
                overlaps += d <= O.get_object(a).footprint + O.get_object(b).footprint
    assert overlaps == 0  # resample_overlaps redraws colliding nominal positions
    assert len(subsets) > 1  # object subsets vary
