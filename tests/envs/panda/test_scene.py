"""The compiled Panda scene: joints, actuators, the asset's fixes (docs/panda.md), cameras, table."""

import importlib.util

import mujoco
import numpy as np
import pytest

from aloha_gpa.envs.panda import cameras, scene
from aloha_gpa.envs.panda.constants import (
    ARM_BODIES,
    ARM_JOINTS,
    CAMERAS,
    FINGER_JOINTS,
    FINGER_OPEN,
    HOME_QPOS,
    TABLE_TOP_Z,
    TCP_OFFSET,
)
from aloha_gpa.geometry import SCENE_BOUNDS


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return scene.robot_spec().compile()


def home_data(model: mujoco.MjModel) -> mujoco.MjData:
    """Data at HOME_QPOS with the fingers open and every control at its home value."""
    data = mujoco.MjData(model)
    for name, value in zip(ARM_JOINTS + FINGER_JOINTS, [*HOME_QPOS, FINGER_OPEN, FINGER_OPEN], strict=True):
        data.joint(name).qpos[0] = value
    data.ctrl[:] = [*HOME_QPOS, FINGER_OPEN, FINGER_OPEN]
    mujoco.mj_forward(model, data)
    return data


def test_seven_arm_and_two_finger_joints_and_nine_actuators(model):
    """7 hinge arm joints, 2 slide fingers (0..0.04 m), one actuator per joint, in that order."""
    names = [model.joint(i).name for i in range(model.njnt)]
    assert names == list(ARM_JOINTS + FINGER_JOINTS)
    assert model.nq == model.nv == 9
    hinge, slide = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE
    assert [int(t) for t in model.jnt_type] == [hinge] * 7 + [slide] * 2
    np.testing.assert_allclose(model.jnt_range[7:], [[0.0, FINGER_OPEN]] * 2)
    assert model.nu == 9
    assert list(model.actuator_trnid[:, 0]) == list(range(9))


def test_gravity_compensation_on_every_arm_body(model):
    """Every arm body (links 0-7 and both fingers) has gravcomp 1; nothing else does."""
    for body in range(model.nbody):
        expected = 1.0 if model.body(body).name in ARM_BODIES else 0.0
        assert model.body_gravcomp[body] == expected, model.body(body).name


def tcp_drift(model: mujoco.MjModel, seconds: float = 2.0) -> float:
    """The TCP's largest distance from its start while the arm is held at HOME for ``seconds``."""
    data = home_data(model)
    tcp = model.site("tcp").id
    start = data.site_xpos[tcp].copy()
    drift = 0.0
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        drift = max(drift, float(np.linalg.norm(data.site_xpos[tcp] - start)))
    return drift


def test_the_arm_holds_home_under_gravity(model):
    """With the controls at HOME the TCP drifts under 0.5 mm over 2 s; without gravcomp it sags further."""
    assert tcp_drift(model) < 5e-4
    spec = scene.robot_spec()
    for name in ARM_BODIES:
        spec.body(name).gravcomp = 0.0
    assert tcp_drift(spec.compile()) > 1e-3  # the check can tell: the servos alone let it sag


def test_every_ctrlrange_equals_its_joint_range(model):
    """Joint 6's ctrlrange is fixed to its joint range (the asset's disagrees); the others agree too."""
    joint6 = model.joint("robot:panda0_joint6").id
    actuator6 = int(np.flatnonzero(model.actuator_trnid[:, 0] == joint6)[0])
    np.testing.assert_array_equal(model.actuator_ctrlrange[actuator6], model.jnt_range[joint6])
    assert model.actuator_ctrllimited.all()
    for actuator in range(model.nu):
        joint = model.actuator_trnid[actuator, 0]
        np.testing.assert_array_equal(model.actuator_ctrlrange[actuator], model.jnt_range[joint])


def test_tcp_site_is_0_2529_m_along_link7_z(model):
    """The ``tcp`` site sits on link 7's z axis at TCP_OFFSET = 0.2529 m (the scaled fingertip centre)."""
    assert pytest.approx(0.2529) == TCP_OFFSET
    site = model.site("tcp")
    assert model.site_bodyid[site.id] == model.body("panda0_link7").id
    data = home_data(model)
    link7 = data.body("panda0_link7")
    offset = data.site_xpos[site.id] - link7.xpos
    np.testing.assert_allclose(offset, 0.2529 * link7.xmat.reshape(3, 3)[:, 2], atol=1e-9)


def test_end_effector_site_is_hidden(model):
    """The shipped ``end_effector`` site is in a group the default viewer and renderer do not show."""
    assert model.site_group[model.site("end_effector").id] not in (0, 1, 2)
    assert model.site_group[model.site("tcp").id] not in (0, 1, 2)


def test_elliptic_cones_and_impratio_10(model):
    """The grasp settings (docs/panda.md, Scene): elliptic friction cones with impratio 10."""
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == 10.0


def test_the_four_cameras_and_their_fovy(model):
    """front / left_shoulder / right_shoulder / wrist exist with fovy 40 / 40 / 40 / 60 degrees."""
    assert CAMERAS == ("front", "left_shoulder", "right_shoulder", "wrist")
    assert [model.camera(name).fovy[0] for name in CAMERAS] == [40.0, 40.0, 40.0, 60.0]
    assert model.cam_bodyid[model.camera("wrist").id] == model.body("panda0_link7").id


def test_front_camera_position_and_optical_axis(model):
    """The front camera at (1.35, 0, 1.58) looks along (-0.906, 0, -0.423): the extrinsics' z column."""
    extrinsic = cameras.extrinsics(home_data(model), "front")
    np.testing.assert_allclose(extrinsic[:3, 3], [1.35, 0.0, 1.58], atol=1e-9)
    np.testing.assert_allclose(extrinsic[:3, 2], [-0.906, 0.0, -0.423], atol=1e-3)
    # OpenCV axes: image +y (down) points down in the world; image +x (right) is world +y, as
    # the camera faces -x
    assert extrinsic[2, 1] < 0
    np.testing.assert_allclose(extrinsic[:3, 0], [0.0, 1.0, 0.0], atol=1e-9)


def test_home_tcp_points_down(model):
    """At HOME the TCP's z axis (the approach direction) points straight down, within 0.1 deg."""
    data = home_data(model)
    approach = data.site("tcp").xmat.reshape(3, 3)[:, 2]
    assert np.degrees(np.arccos(-approach[2])) < 0.1


def test_table_top_and_the_workspace_cube(model):
    """The table top is at TABLE_TOP_Z, and SCENE_BOUNDS stands on it: its footprint lies on the table."""
    table = model.geom("table")
    assert table.pos[2] + table.size[2] == pytest.approx(TABLE_TOP_Z)
    x0, y0, z0, x1, y1, z1 = SCENE_BOUNDS
    assert z0 < TABLE_TOP_Z < z1
    assert table.pos[0] - table.size[0] <= x0 < x1 <= table.pos[0] + table.size[0]
    assert table.pos[1] - table.size[1] <= y0 < y1 <= table.pos[1] + table.size[1]
    data = home_data(model)
    base = data.body("panda0_link0").xpos
    assert base[2] == pytest.approx(TABLE_TOP_Z)
    assert x0 <= base[0] <= x1 and y0 <= base[1] <= y1
    tcp = data.site("tcp").xpos
    assert np.all(tcp >= SCENE_BOUNDS[:3]) and np.all(tcp <= SCENE_BOUNDS[3:])


def test_missing_gymnasium_robotics_names_the_package(monkeypatch):
    """Without gymnasium_robotics, building the scene raises a RuntimeError that names the package."""
    real_find_spec = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        return None if name == "gymnasium_robotics" else real_find_spec(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    with pytest.raises(RuntimeError, match="gymnasium-robotics"):
        scene.robot_spec()
