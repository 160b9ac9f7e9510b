"""Invariants over every task x mode x control rate (in the spirit of dm_control's suite_test)."""

import itertools

import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.envs.aloha.constants import INSERTION_RANGES, TRANSFER_CUBE_RANGES

VARIANTS = list(itertools.product(envs.ALL_TASKS, envs.SUITES["aloha"].modes, (50, 100)))
SMALL = (48, 64)
EE_KEYS = ("mocap_pose_left", "mocap_pose_right", "gripper_ctrl")


def make(task, mode, hz, seed=0, cameras=("top",)):
    return envs.load(task, mode=mode, control_hz=hz, cameras=cameras, image_size=SMALL, seed=seed)


def hold_action(env, observation):
    """The action that keeps the robot where it starts (mid-range grippers)."""
    if env.task.mode == "joint":
        action = observation["qpos"].copy()
        action[[6, 13]] = 0.5
        return action
    return np.concatenate([observation["mocap_pose_left"], [0.5], observation["mocap_pose_right"], [0.5]])


def rollout(env, steps):
    observation = env.reset().observation
    states, observations = [env.physics.get_state().copy()], [observation]
    for _ in range(steps):
        time_step = env.step(hold_action(env, observation))
        states.append(env.physics.get_state().copy())
        observations.append(time_step.observation)
    return states, observations


@pytest.mark.parametrize(("task", "mode", "hz"), VARIANTS)
def test_observation_keys_shapes_dtypes(task, mode, hz):
    env = make(task, mode, hz)
    _, observations = rollout(env, 3)
    env_state_size = 7 if task == "transfer_cube" else 14
    expected = ["qpos", "qvel", "env_state", "images"] + (list(EE_KEYS) if mode == "ee" else [])
    for observation in observations:
        assert list(observation) == expected
        assert observation["qpos"].shape == (14,) and observation["qpos"].dtype == np.float64
        assert observation["qvel"].shape == (14,)
        assert observation["env_state"].shape == (env_state_size,)
        assert list(observation["images"]) == ["top"]
        image = observation["images"]["top"]
        assert image.shape == (*SMALL, 3) and image.dtype == np.uint8 and image.max() > 0
        if mode == "ee":
            shapes = [observation[k].shape for k in EE_KEYS]
            assert shapes == [(7,), (7,), (4,)]
        for key, value in observation.items():
            if key != "images":
                assert np.all(np.isfinite(value)), key
    action_size = 14 if mode == "joint" else 16
    assert env.action_spec().shape == (action_size,)


@pytest.mark.parametrize(("task", "mode", "hz"), VARIANTS)
def test_same_seed_same_episode_bit_for_bit(task, mode, hz):
    states_a, obs_a = rollout(make(task, mode, hz, seed=7), 5)
    states_b, obs_b = rollout(make(task, mode, hz, seed=7), 5)
    for a, b in zip(states_a, states_b, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(obs_a[-1]["images"]["top"], obs_b[-1]["images"]["top"])


@pytest.mark.parametrize(("task", "mode", "hz"), VARIANTS)
def test_resets_randomised_within_ranges(task, mode, hz):
    env = make(task, mode, hz, cameras=())
    starts = np.array([env.reset().observation["env_state"] for _ in range(8)])
    ranges = TRANSFER_CUBE_RANGES["box"] if task == "transfer_cube" else None
    bodies = (
        [(0, TRANSFER_CUBE_RANGES["box"])]
        if ranges
        else [
            (0, INSERTION_RANGES["peg"]),
            (7, INSERTION_RANGES["socket"]),
        ]
    )
    for offset, body_ranges in bodies:
        low, high = np.array(body_ranges).T
        positions = starts[:, offset : offset + 3]
        assert np.all(positions >= low) and np.all(positions <= high)
        assert len(np.unique(positions[:, 0])) == len(positions), "x must differ between resets"
        np.testing.assert_array_equal(starts[:, offset + 3 : offset + 7], [[1, 0, 0, 0]] * len(starts))


@pytest.mark.parametrize(("task", "mode", "hz"), VARIANTS)
def test_observations_do_not_share_memory_across_steps(task, mode, hz):
    _, observations = rollout(make(task, mode, hz), 2)
    first, second = observations[1], observations[2]
    for key in first:
        if key == "images":
            assert not np.shares_memory(first["images"]["top"], second["images"]["top"])
        else:
            assert not np.shares_memory(first[key], second[key]), key


def test_seed_sequences_match_acts_sampler():
    """Seed s draws the same cube position as ACT's / gym-aloha's ``sample_box_pose(s)``."""
    from gym_aloha.utils import sample_box_pose, sample_insertion_pose

    for seed in (0, 1, 42):
        cube = envs.load("transfer_cube", cameras=(), seed=seed).reset().observation["env_state"]
        np.testing.assert_allclose(cube, sample_box_pose(seed))
        objects = envs.load("insertion", cameras=(), seed=seed).reset().observation["env_state"]
        np.testing.assert_allclose(objects, np.concatenate(sample_insertion_pose(seed)))


def test_cameras_empty_renders_nothing():
    observation = make("transfer_cube", "joint", 50, cameras=()).reset().observation
    assert observation["images"] == {}


def test_requested_cameras_exactly():
    env = envs.load("insertion", cameras=("left_wrist", "angle"), image_size=(30, 40), seed=0)
    images = env.reset().observation["images"]
    assert list(images) == ["left_wrist", "angle"]
    assert all(image.shape == (30, 40, 3) for image in images.values())
    assert not np.array_equal(images["left_wrist"], images["angle"])
