"""End-effector control: targets are reached at bounded speed, so any action is simulatable."""

import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.envs.aloha.constants import EE_MAX_ANGULAR_SPEED, EE_MAX_SPEED


@pytest.mark.parametrize("hz", [50, 100])
def test_large_jump_is_spread_over_steps(hz):
    env = envs.load("transfer_cube", mode="ee", control_hz=hz, cameras=(), seed=0)
    observation = env.reset().observation
    start = observation["mocap_pose_right"].copy()
    target = start.copy()
    target[:3] += [0.0, 0.0, 0.2]
    action = np.concatenate([observation["mocap_pose_left"], [1.0], target, [1.0]])
    moved = env.step(action).observation["mocap_pose_right"][:3] - start[:3]
    np.testing.assert_allclose(moved, [0.0, 0.0, EE_MAX_SPEED / hz], atol=1e-12)
    for _ in range(hz):  # one second is enough for 0.2 m at 1 m/s
        observation = env.step(action).observation
    np.testing.assert_allclose(observation["mocap_pose_right"], target, atol=1e-9)


def test_turn_rate_is_bounded():
    env = envs.load("insertion", mode="ee", cameras=(), seed=0)
    observation = env.reset().observation
    half_turn = np.array([0.0, 0.0, 0.0, 1.0])  # 180 degrees about z
    action = np.concatenate(
        [observation["mocap_pose_left"][:3], half_turn, [1.0], observation["mocap_pose_right"], [1.0]]
    )
    quat = env.step(action).observation["mocap_pose_left"][3:]
    angle = 2 * np.arccos(min(abs(quat[0]), 1.0))
    assert angle == pytest.approx(EE_MAX_ANGULAR_SPEED / 50, rel=1e-9)


@pytest.mark.parametrize("physics", list(envs.SUITES["aloha"].physics_profiles))
def test_random_actions_keep_the_physics_valid(physics):
    env = envs.load("transfer_cube", mode="ee", cameras=(), physics=physics, seed=0)
    spec = env.action_spec()
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(60):  # PhysicsError would propagate and fail the test
        env.step(rng.uniform(spec.minimum, spec.maximum))
    assert np.all(np.isfinite(env.physics.data.qacc))
