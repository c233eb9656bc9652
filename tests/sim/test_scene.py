"""The MJCF scene: Franka from gymnasium-robotics, tcp site, cameras, actuators, fixtures."""

from __future__ import annotations

import mujoco
import numpy as np

from assistron.sim import objects as O
from assistron.sim import scene as S


def test_model_compiles_with_expected_parts():
    m = S.build_model()
    assert m.site(S.TCP_SITE).id >= 0
    for cam in (S.EXTERIOR_CAMERA, S.WRIST_CAMERA):
        assert m.camera(cam).id >= 0
    # wrist camera is attached to the hand (link 7), the exterior camera to the world
    assert m.body(m.cam_bodyid[m.camera(S.WRIST_CAMERA).id]).name == "panda0_link7"
    assert m.cam_bodyid[m.camera(S.EXTERIOR_CAMERA).id] == 0
    assert m.nu == 9  # 7 joint-velocity actuators + 2 finger actuators on one command
    for name in (*O.object_names(), "drawer"):
        assert m.body(name).id > 0
    assert m.vis.quality.shadowsize == 0 and m.vis.quality.offsamples == 0
    np.testing.assert_allclose(m.opt.timestep * S.SceneConfig().substeps, 1 / 15, rtol=1e-3)


def test_meshes_come_from_installed_package():
    xml = S.build_mjcf()
    assert str(S.franka_assets_dir() / "meshes") in xml
    assert "site-packages" in str(S.franka_assets_dir()) or "gymnasium_robotics" in str(
        S.franka_assets_dir()
    )


def test_home_pose_points_tcp_down_between_fingers():
    m = S.build_model()
    d = mujoco.MjData(m)
    for k, j in enumerate(S.ARM_JOINTS):
        d.qpos[m.jnt_qposadr[m.joint(j).id]] = S.HOME_QPOS[k]
    mujoco.mj_kinematics(m, d)
    z_axis = d.site_xmat[m.site(S.TCP_SITE).id].reshape(3, 3)[:, 2]
    assert z_axis[2] < -0.99
    left = d.xpos[m.body("panda0_leftfinger").id]
    right = d.xpos[m.body("panda0_rightfinger").id]
    tcp = d.site_xpos[m.site(S.TCP_SITE).id]
    # tcp lies on the line midway between the fingers, below the finger bases
    np.testing.assert_allclose(tcp[:2], 0.5 * (left + right)[:2], atol=2e-3)
    assert tcp[2] < left[2]


def test_lookat_xyaxes_is_orthonormal():
    xy = np.array([float(v) for v in S.lookat_xyaxes(np.ones(3), np.zeros(3)).split()])
    x, y = xy[:3], xy[3:]
    assert abs(x @ y) < 1e-4 and abs(np.linalg.norm(x) - 1) < 1e-4
    z = np.cross(x, y)  # camera looks along -z
    np.testing.assert_allclose(-z, -np.ones(3) / np.sqrt(3), atol=1e-4)
