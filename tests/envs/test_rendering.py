"""Render settings change how images are drawn, not what they show."""

import numpy as np

from aloha_gpa import envs
from aloha_gpa.envs import RenderConfig


def first_image(render, camera="top"):
    env = envs.load("transfer_cube", cameras=(camera,), image_size=(120, 160), seed=0, render=render)
    return env.reset().observation["images"][camera].astype(np.float64)


def test_default_render_config_keeps_the_scene_look():
    assert RenderConfig() == RenderConfig(shadows=True, reflections=True, multisampling=True)
    np.testing.assert_array_equal(first_image(None), first_image(RenderConfig()))


def test_fast_render_is_close_to_default_but_not_identical():
    default, fast = first_image(None), first_image(RenderConfig.fast())
    difference = np.abs(default - fast)
    assert difference.max() > 0  # shadows and anti-aliasing really are off
    assert difference.mean() < 10.0  # same scene, same camera (8-bit intensities)


def test_each_setting_matters():
    default = first_image(None)
    for change in ({"shadows": False}, {"multisampling": False}):
        assert np.abs(first_image(RenderConfig(**change)) - default).max() > 0, change
