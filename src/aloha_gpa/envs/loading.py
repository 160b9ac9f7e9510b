"""``load()``: build a dm_control ALOHA environment from validated arguments."""

from __future__ import annotations

import numpy as np
from dm_control.rl import control

from aloha_gpa.constants import CONTROL_RATES, DEFAULT_IMAGE_SIZE, EPISODE_DURATION_S, PHYSICS_TIMESTEP
from aloha_gpa.envs.aloha import TASKS
from aloha_gpa.envs.aloha.base import make_environment
from aloha_gpa.envs.physics import AlohaPhysics
from aloha_gpa.envs.profiles import get_profile
from aloha_gpa.envs.rendering import RenderConfig, check_cameras, check_image_size

ALL_TASKS = tuple(TASKS)
"""Every task name: ``("transfer_cube", "insertion")``."""
MODES = ("joint", "ee")
"""Control modes: joint-space position targets or end-effector (mocap) poses."""


def load(
    task: str,
    *,
    mode: str = "joint",
    control_hz: int = 50,
    cameras: tuple[str, ...] = ("top",),
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
    physics: str = "act2023",
    seed: int | np.random.RandomState | None = None,
    render: RenderConfig | None = None,
) -> control.Environment:
    """A dm_control ``Environment`` for one ALOHA task.

    Args:
        task: one of :data:`ALL_TASKS`.
        mode: ``"joint"`` (14-D joint targets) or ``"ee"`` (16-D mocap poses + grippers).
        control_hz: 50 or 100; the physics steps at 2 ms either way and episodes last 8 s.
        cameras: cameras rendered into ``observation["images"]``; ``()`` renders nothing.
        image_size: (height, width) of every image.
        physics: physics profile name (``"act2023"`` or ``"current"``, see ``envs.profiles``).
        seed: seed (or RandomState) of the task's RNG, which draws the object poses.
        render: image quality settings; ``None`` keeps the scene's own look.

    Returns:
        The environment; ``env.task.progress`` holds the stage, success and strict success,
        ``env.physics.profile`` the physics profile.
    """
    if task not in TASKS:
        raise ValueError(f"task: unknown task {task!r}; allowed: {list(TASKS)}")
    if mode not in MODES:
        raise ValueError(f"mode: unknown mode {mode!r}; allowed: {list(MODES)}")
    if control_hz not in CONTROL_RATES:
        raise ValueError(f"control_hz: {control_hz!r} is not supported; allowed: {list(CONTROL_RATES)}")
    cameras = check_cameras(cameras)
    image_size = check_image_size(image_size)
    if render is not None and not isinstance(render, RenderConfig):
        raise ValueError(f"render: expected a RenderConfig or None, got {type(render).__name__}")
    profile = get_profile(physics)

    sim = AlohaPhysics.load(task, mode, profile)
    if sim.timestep() != PHYSICS_TIMESTEP:
        raise RuntimeError(f"scene timestep {sim.timestep()} s differs from {PHYSICS_TIMESTEP} s")
    task_instance = TASKS[task](
        mode=mode,
        control_hz=control_hz,
        cameras=cameras,
        image_size=image_size,
        render=render or RenderConfig(),
        random=seed,
    )
    return make_environment(sim, task_instance, EPISODE_DURATION_S)
