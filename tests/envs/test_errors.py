"""Bad arguments raise ValueError naming the argument and the allowed values."""

import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from aloha_gpa import envs


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"task": "fold_laundry"},
            r"task: unknown task 'fold_laundry'; allowed: \['transfer_cube', 'insertion', 'open_drawer', ",
        ),
        ({"control_hz": 30}, r"control_hz: 30 is not supported; allowed: \[50, 100\]"),
        ({"mode": "torque"}, r"mode: unknown mode 'torque'; allowed: \['joint', 'ee'\]"),
        ({"cameras": ("top", "ceiling")}, r"cameras: unknown camera\(s\) \['ceiling'\]; allowed: \['top'"),
        ({"cameras": ("top", "top")}, r"cameras: each camera may appear once"),
        ({"image_size": (0, 64)}, r"image_size: expected two positive integers"),
        ({"image_size": 64}, r"image_size: expected \(height, width\)"),
        ({"physics": "mujoco2"}, r"physics: unknown profile 'mujoco2'; allowed: \['act2023', 'current'\]"),
        ({"render": {"shadows": False}}, r"render: expected a RenderConfig, got dict"),
        ({"seed": -1}, r"seed: expected None or an integer >= 0, got -1"),
    ],
)
def test_bad_load_arguments(kwargs, message):
    arguments = {"task": "transfer_cube", **kwargs}
    with pytest.raises(ValueError, match=message):
        envs.load(arguments.pop("task"), **arguments)


@pytest.mark.parametrize(("mode", "size"), [("joint", 14), ("ee", 16)])
def test_wrong_action_shape(mode, size):
    env = envs.load("insertion", mode=mode, cameras=())
    env.reset()
    with pytest.raises(ValueError, match=rf"action: expected shape \({size},\) in {mode} mode, got \(13,\)"):
        env.step(np.zeros(13))


def test_non_finite_action():
    env = envs.load("transfer_cube", cameras=())
    env.reset()
    with pytest.raises(ValueError, match="action: expected finite values"):
        env.step(np.full(14, np.nan))


def test_gym_make_rejects_bad_arguments():
    with pytest.raises(ValueError, match="control_hz"):
        gymnasium.make("aloha_gpa/TransferCube-v0", control_hz=30)
    with pytest.raises(ValueError, match="render_mode"):
        gymnasium.make("aloha_gpa/Insertion-v0", render_mode="ansi")


def test_missing_gl_backend_gives_one_clear_error():
    """GLFW without a display cannot make a context; the user gets our message, not mujoco's."""
    code = (
        "import aloha_gpa\n"
        "from aloha_gpa import envs\n"
        "try:\n"
        "    envs.load('transfer_cube', image_size=(8, 8)).reset()\n"
        "except envs.GLUnavailableError as error:\n"
        "    print(error)\n"
    )
    environment = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    environment["MUJOCO_GL"] = "glfw"
    result = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "could not create an OpenGL context" in result.stdout
    assert "MUJOCO_GL='glfw'" in result.stdout and "apt-get install libegl1" in result.stdout


def test_importing_the_package_selects_egl():
    environment = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    code = "import os, aloha_gpa; print(os.environ['MUJOCO_GL'])"
    result = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True)
    assert result.stdout.strip() == "egl", result.stderr


def test_rendering_then_torch_compilers_do_not_crash():
    """Mesa's EGL (system LLVM) followed by triton (bundled LLVM) used to segfault."""
    code = (
        "import aloha_gpa\n"
        "from aloha_gpa import envs\n"
        "envs.load('transfer_cube', image_size=(8, 8)).reset()\n"
        "import torchvision.ops, torch._dynamo\n"
        "print('ok')\n"
    )
    environment = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    result = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-2000:]
