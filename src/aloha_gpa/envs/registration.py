"""gymnasium ids, registered by entry-point string when ``aloha_gpa`` is imported.

Registration imports no scene: gymnasium imports the entry point's module (and the suite builds
its scene) only when ``gymnasium.make`` is called, as gymnasium registers its own environments.
ALOHA tasks are ``aloha_gpa/<Task>-v0`` (continuous control); Panda tasks are
``aloha_gpa/Panda-<Task>-v0`` (keyframe actions).
"""

from __future__ import annotations

import gymnasium

from aloha_gpa.envs.panda.constants import TASKS as PANDA_TASKS


def camel_case(task: str) -> str:
    """``open_drawer`` -> ``OpenDrawer``."""
    return "".join(part.capitalize() for part in task.split("_"))


GYM_IDS = {
    "transfer_cube": "aloha_gpa/TransferCube-v0",
    "insertion": "aloha_gpa/Insertion-v0",
}
"""gymnasium id per ALOHA task (continuous control)."""
PANDA_GYM_IDS = {task: f"aloha_gpa/Panda-{camel_case(task)}-v0" for task in PANDA_TASKS}
"""gymnasium id per Panda task (the keyframe environment)."""

KEYFRAME_ENTRY_POINT = "aloha_gpa.envs.panda.keyframe_env:KeyframeEnv"
_ENTRY_POINTS = (
    (GYM_IDS, "aloha_gpa.envs.gym_env:SuiteGymEnv"),
    (PANDA_GYM_IDS, KEYFRAME_ENTRY_POINT),
)


def register_panda_gym_env(task: str) -> str:
    """Register the keyframe environment of a Panda task added at run time; returns its id."""
    env_id = PANDA_GYM_IDS.setdefault(task, f"aloha_gpa/Panda-{camel_case(task)}-v0")
    if env_id not in gymnasium.registry:
        gymnasium.register(id=env_id, entry_point=KEYFRAME_ENTRY_POINT, kwargs={"task": task})
    return env_id


def register_gym_envs() -> None:
    """Register every task with gymnasium (idempotent)."""
    for ids, entry_point in _ENTRY_POINTS:
        for task, env_id in ids.items():
            if env_id not in gymnasium.registry:
                gymnasium.register(id=env_id, entry_point=entry_point, kwargs={"task": task})
