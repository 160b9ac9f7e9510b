"""gymnasium ids, registered by entry-point string when ``aloha_gpa`` is imported.

Registration imports no scene: gymnasium imports ``gym_env`` (and the suite builds its scene)
only when ``gymnasium.make`` is called, as gymnasium registers its own environments.
"""

from __future__ import annotations

import gymnasium

GYM_IDS = {
    "transfer_cube": "aloha_gpa/TransferCube-v0",
    "insertion": "aloha_gpa/Insertion-v0",
}
"""gymnasium id per task."""


def register_gym_envs() -> None:
    """Register every task with gymnasium (idempotent)."""
    for task, env_id in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="aloha_gpa.envs.gym_env:SuiteGymEnv",
                kwargs={"task": task},
            )
