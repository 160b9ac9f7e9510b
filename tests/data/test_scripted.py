"""Scripted policies: timing in seconds, rate independence, noise, and success in act2023."""

import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.data.chunk.generate import rollout_scripted
from aloha_gpa.envs import EnvConfig
from aloha_gpa.envs.aloha.scripted import POLICIES


def first_observation(task, hz=50, seed=0):
    return envs.load(task, mode="ee", control_hz=hz, cameras=(), seed=seed).reset().observation


@pytest.mark.parametrize("task", envs.ALL_TASKS)
def test_same_trajectory_in_time_at_50_and_100_hz(task):
    observation = first_observation(task)
    actions = {}
    for hz in (50, 100):
        policy = POLICIES[task](hz)
        policy.reset(observation)
        actions[hz] = np.array([policy() for _ in range(8 * hz)])
    np.testing.assert_allclose(actions[100][::2], actions[50], atol=1e-12)
    assert not np.allclose(actions[100][1::2], actions[50])  # odd steps lie between waypoints


def test_close_times_follow_acts_scripts():
    transfer = POLICIES["transfer_cube"](50)
    transfer.reset(first_observation("transfer_cube"))
    assert transfer.close_times() == {"left": [310 / 50], "right": [170 / 50]}
    insertion = POLICIES["insertion"](50)
    insertion.reset(first_observation("insertion"))
    assert insertion.close_times() == {"left": [220 / 50], "right": [220 / 50]}


def test_noise_is_seeded_and_off_by_default():
    observation = first_observation("transfer_cube")

    def run(**kwargs):
        policy = POLICIES["transfer_cube"](50, **kwargs)
        policy.reset(observation)
        return np.array([policy() for _ in range(50)])

    clean, a, b, c = run(), run(noise=0.01, seed=1), run(noise=0.01, seed=1), run(noise=0.01, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    deviation = np.abs(a - clean)[:, [0, 1, 2, 8, 9, 10]]
    assert 0 < deviation.max() <= 0.01
    np.testing.assert_array_equal(np.delete(a - clean, [0, 1, 2, 8, 9, 10], axis=1), 0)


@pytest.mark.parametrize("task", envs.ALL_TASKS)
def test_scripted_motion_stays_under_the_ee_speed_limits(task):
    """The mocap rate limiter never engages for the scripts: the mocap goes where commanded."""
    env = envs.load(task, mode="ee", cameras=(), seed=0)
    observation = env.reset().observation
    policy = POLICIES[task](50)
    policy.reset(observation)
    for _ in range(400):
        action = policy()
        observation = env.step(action).observation
        for arm, offset in (("left", 0), ("right", 8)):
            commanded = action[offset : offset + 7].copy()
            commanded[3:] /= np.linalg.norm(commanded[3:])
            reached = observation[f"mocap_pose_{arm}"]
            assert np.allclose(reached, commanded, atol=1e-9) or np.allclose(
                reached[3:], -commanded[3:], atol=1e-9
            )


@pytest.mark.parametrize("task", envs.ALL_TASKS)
@pytest.mark.parametrize("hz", [50, 100])
def test_scripts_succeed_in_act2023(task, hz):
    for seed in (0, 1):
        rollout = rollout_scripted(EnvConfig(task, control_hz=hz, physics="act2023"), seed)
        assert rollout.ee_max_stage == 4 and rollout.success and rollout.strict_success, seed
        assert rollout.actions.shape == (8 * hz, 14)
