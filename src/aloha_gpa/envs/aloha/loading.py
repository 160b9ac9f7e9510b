"""The ALOHA suite's builder: an :class:`EnvConfig` -> scene, Task and dm_control Environment."""

from __future__ import annotations

from dm_control.rl import control

from aloha_gpa.envs.aloha.base import AlohaTask
from aloha_gpa.envs.aloha.constants import EPISODE_DURATION_S, PHYSICS_TIMESTEP
from aloha_gpa.envs.aloha.insertion import InsertionTask
from aloha_gpa.envs.aloha.physics import AlohaPhysics
from aloha_gpa.envs.aloha.profiles import PROFILES
from aloha_gpa.envs.aloha.transfer_cube import TransferCubeTask
from aloha_gpa.envs.config import EnvConfig

TASK_CLASSES: dict[str, type[AlohaTask]] = {task.name: task for task in (TransferCubeTask, InsertionTask)}
"""The Task class of every task of :data:`~aloha_gpa.envs.aloha.constants.TASKS`."""


def build(config: EnvConfig) -> control.Environment:
    """A dm_control ``Environment`` for ``config`` (already checked against the suite); the task's
    RNG is seeded from ``config.seed``."""
    physics = AlohaPhysics.load(config.task, config.mode, PROFILES[config.physics])
    if physics.timestep() != PHYSICS_TIMESTEP:
        raise RuntimeError(f"scene timestep {physics.timestep()} s differs from {PHYSICS_TIMESTEP} s")
    task = TASK_CLASSES[config.task](config, random=config.seed)
    return control.Environment(
        physics,
        task,
        time_limit=EPISODE_DURATION_S,
        control_timestep=1.0 / config.control_hz,
        flat_observation=False,
    )
