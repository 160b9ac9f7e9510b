"""Render settings change how images are drawn, not what they show."""

import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.cli import main
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.envs.config import DEFAULT_SHADOW_SIZE

LOOK_PSNR_FLOOR_DB = 45.0
"""The README's promise for the default look against the scene's own (measured: 48 dB)."""


def first_image(render, camera="top", image_size=(120, 160), task="transfer_cube"):
    env = envs.load(task, cameras=(camera,), image_size=image_size, seed=0, render=render)
    return env.reset().observation["images"][camera].astype(np.float64)


def psnr(image, reference) -> float:
    return float(10 * np.log10(255.0**2 / np.mean((image - reference) ** 2)))


def test_default_render_config_keeps_the_scene_look():
    assert RenderConfig() == RenderConfig(
        shadows=True, reflections=True, multisampling=True, shadow_size=DEFAULT_SHADOW_SIZE
    )
    np.testing.assert_array_equal(first_image(None), first_image(RenderConfig()))


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_default_shadow_map_is_within_the_stated_psnr_of_the_scene_look(task):
    """The 1024 map against the scene's 4096 one, full-size frames: close, yet really applied."""
    scene = first_image(RenderConfig(shadow_size=None), image_size=(480, 640), task=task)
    default = first_image(RenderConfig(), image_size=(480, 640), task=task)
    assert np.abs(default - scene).max() > 0  # the map size reached the renderer
    assert psnr(default, scene) >= LOOK_PSNR_FLOOR_DB
    np.testing.assert_array_equal(  # None is the scene's own value
        scene, first_image(RenderConfig(shadow_size=4096), image_size=(480, 640), task=task)
    )


def test_fast_render_is_close_to_default_but_not_identical():
    default, fast = first_image(None), first_image(RenderConfig.fast())
    difference = np.abs(default - fast)
    assert difference.max() > 0  # shadows and anti-aliasing really are off
    assert difference.mean() < 10.0  # same scene, same camera (8-bit intensities)


def test_each_setting_matters():
    default = first_image(None)
    for change in ({"shadows": False}, {"multisampling": False}, {"shadow_size": 256}):
        assert np.abs(first_image(RenderConfig(**change)) - default).max() > 0, change


@pytest.mark.parametrize("size", [0, -4, 1.5, True, "4096", 32768])
def test_bad_shadow_size_is_a_one_line_error(size):
    with pytest.raises(ValueError, match=r"^shadow_size: expected None or an integer in \[1, 16384\], got"):
        RenderConfig(shadow_size=size)


def test_shadow_size_is_stored_only_where_shadows_are_drawn():
    assert RenderConfig(shadows=False, shadow_size=4096).shadow_size is None
    assert RenderConfig.fast() == RenderConfig(shadows=False, multisampling=False, shadow_size=None)
    assert RenderConfig(shadow_size=np.int64(2048)).shadow_size == 2048


def test_a_render_config_saved_before_shadow_size_keeps_the_scene_map():
    old = {"shadows": True, "reflections": True, "multisampling": True}
    assert RenderConfig.from_dict(old) == RenderConfig(shadow_size=None)
    assert RenderConfig.from_dict({**old, "shadows": False, "multisampling": False}).is_fast
    config = EnvConfig("transfer_cube", render=RenderConfig(shadow_size=512))
    assert EnvConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match=r"^render: .*'shadow_map'"):
        RenderConfig.from_dict({**old, "shadow_map": 5})


def test_generate_rejects_a_bad_shadow_size_in_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["generate", "--task", "transfer_cube", "--shadow-size", "0", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert (
        err.startswith("aloha-gpa: error: shadow_size: expected None or an integer") and err.count("\n") == 1
    )
    assert not out.exists()
