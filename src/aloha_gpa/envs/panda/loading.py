"""The Panda suite's builder: an :class:`EnvConfig` -> scene with the task's objects, Task, Environment."""

from __future__ import annotations

import importlib

from dm_control.mujoco import wrapper
from dm_control.rl import control

from aloha_gpa.envs.config import EnvConfig
from aloha_gpa.envs.panda import TASK_DEFINITIONS
from aloha_gpa.envs.panda.constants import CONTROL_HZ, EPISODE_DURATION_S, PHYSICS_TIMESTEP
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.scene import robot_spec
from aloha_gpa.envs.panda.task import PandaTask, TaskDefinition


def task_definition(task: str) -> TaskDefinition:
    """A fresh definition object for ``task``."""
    module, name = TASK_DEFINITIONS[task].split(":")
    return getattr(importlib.import_module(module), name)()


def build(config: EnvConfig) -> control.Environment:
    """A dm_control ``Environment`` for ``config``; the task's RNG is seeded from ``config.seed``."""
    definition = task_definition(config.task)
    spec = robot_spec()
    definition.add_objects(spec)
    physics = PandaPhysics.from_model(wrapper.MjModel(spec.compile()))
    if physics.timestep() != PHYSICS_TIMESTEP:
        raise RuntimeError(f"scene timestep {physics.timestep()} s differs from {PHYSICS_TIMESTEP} s")
    task = PandaTask(config, definition, random=config.seed)
    return control.Environment(
        physics,
        task,
        time_limit=EPISODE_DURATION_S,
        control_timestep=1.0 / CONTROL_HZ,
        flat_observation=False,
    )
