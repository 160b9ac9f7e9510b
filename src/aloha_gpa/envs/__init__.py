"""ALOHA simulation environments on dm_control, and their gymnasium registration.

``load(task, ...)`` returns a dm_control ``Environment``; ``gymnasium.make("aloha_gpa/...")``
returns the same simulation behind gymnasium's API.
"""

from aloha_gpa.envs.loading import ALL_TASKS, MODES, load
from aloha_gpa.envs.profiles import PROFILES, PhysicsProfile
from aloha_gpa.envs.registration import GYM_IDS, register_gym_envs
from aloha_gpa.envs.rendering import GLUnavailableError, RenderConfig

register_gym_envs()

__all__ = [
    "ALL_TASKS",
    "GYM_IDS",
    "MODES",
    "PROFILES",
    "GLUnavailableError",
    "PhysicsProfile",
    "RenderConfig",
    "load",
    "register_gym_envs",
]
