"""The physics profile is part of the environment: exposed, applied, and measurably different."""

import mujoco
import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.envs.aloha.constants import gripper_body
from aloha_gpa.envs.aloha.motion import MocapDriver


@pytest.mark.parametrize("name", list(envs.SUITES["aloha"].physics_profiles))
@pytest.mark.parametrize("mode", envs.SUITES["aloha"].modes)
def test_profile_is_exposed_and_applied(name, mode):
    env = envs.load("insertion", mode=mode, cameras=(), physics=name)
    model = env.physics.model
    assert env.physics.profile.name == name
    multiccd_off = bool(model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    assert multiccd_off == (name == "act2023")
    if mode == "ee":
        translational, rotational = model.body_invweight0[model.name2id(gripper_body("left"), "body")]
        assert (rotational == translational) == (name == "act2023")


def tracking_at_grasp_waypoints(profile):
    """Both arms through ACT's insertion pick (above +8 cm, down -3 cm, hold until the close):
    the weld's (position, orientation) error per arm at the moment the grippers close."""
    env = envs.load("insertion", mode="ee", cameras=(), physics=profile, seed=0)
    observation = env.reset().observation
    state = observation["env_state"]
    targets = {"right": state[:3], "left": state[7:10]}
    driver = MocapDriver(env, observation)
    driver.move({arm: xyz + [0, 0, 0.08] for arm, xyz in targets.items()}, 120)
    driver.move({arm: xyz + [0, 0, -0.03] for arm, xyz in targets.items()}, 50)
    driver.hold(50)
    return np.array([env.physics.mocap_tracking_error(arm) for arm in ("left", "right")])


def test_ee_tracking_error_at_grasp_waypoints_per_profile():
    act2023 = tracking_at_grasp_waypoints("act2023")
    current = tracking_at_grasp_waypoints("current")
    # Position: both profiles settle within a few millimetres (gravity sag of the soft weld).
    assert np.all(act2023[:, 0] < 5e-3) and np.all(current[:, 0] < 5e-3)
    # Orientation: act2023 holds the pick pitch to ~0.01 degree; current lags by several
    # degrees, which at the fingertips (13.5 cm from gripper_link) is centimetres.
    assert np.all(act2023[:, 1] < np.deg2rad(0.1))
    assert np.all(current[:, 1] > np.deg2rad(3.0))


def test_profile_changes_grasp_outcome():
    """ACT's cube pick grasps in act2023 and misses in current MuJoCo (the version trap)."""
    outcomes = {}
    for profile in envs.SUITES["aloha"].physics_profiles:
        env = envs.load("transfer_cube", mode="ee", cameras=(), physics=profile, seed=0)
        observation = env.reset().observation
        MocapDriver(env, observation).grasp({"right": observation["env_state"][:3]}, -0.015)
        outcomes[profile] = env.task.progress.stage
    assert outcomes == {"act2023": 1, "current": 0}
