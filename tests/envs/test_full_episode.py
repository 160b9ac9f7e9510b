"""Full-length, full-resolution episodes (slow: run with `make test-slow`)."""

import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.envs.aloha.constants import CAMERAS


@pytest.mark.slow
@pytest.mark.parametrize("task", envs.ALL_TASKS)
def test_full_episode_at_480x640_is_deterministic(task):
    finals = []
    for _ in range(2):
        env = envs.load(task, seed=5)
        time_step = env.reset()
        action = time_step.observation["qpos"] + 0.05
        steps = 0
        while not time_step.last():
            time_step = env.step(action)
            steps += 1
        assert steps == 400
        finals.append((env.physics.get_state().copy(), time_step.observation["images"]["top"]))
    np.testing.assert_array_equal(finals[0][0], finals[1][0])
    np.testing.assert_array_equal(finals[0][1], finals[1][1])
    assert finals[0][1].shape == (480, 640, 3)


@pytest.mark.slow
def test_every_camera_renders_at_full_resolution():
    env = envs.load("insertion", mode="ee", cameras=CAMERAS, seed=0)
    images = env.reset().observation["images"]
    assert list(images) == list(CAMERAS)
    for camera, image in images.items():
        assert image.shape == (480, 640, 3) and image.std() > 1.0, camera
