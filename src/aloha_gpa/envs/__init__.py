"""Environments: suites of dm_control tasks (``SUITES``), their settings (``EnvConfig``) and
their gymnasium registration.

``load(task, ...)`` returns a dm_control ``Environment`` of whichever suite defines ``task``;
``gymnasium.make("aloha_gpa/...")`` returns the same simulation behind gymnasium's API. Importing
this package imports no simulator: a suite's scene loads when an environment is made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from aloha_gpa.envs.config import EnvConfig, RenderConfig
from aloha_gpa.envs.registration import GYM_IDS, PANDA_GYM_IDS, register_gym_envs
from aloha_gpa.envs.suite import SUITES, Stage, Suite, suite_of

if TYPE_CHECKING:
    from dm_control.rl import control

register_gym_envs()


def make(config: EnvConfig) -> control.Environment:
    """The dm_control ``Environment`` that ``config`` describes (built by its suite)."""
    return config.suite.build(config)


def load(
    task: str,
    *,
    mode: str | None = None,
    control_hz: int | None = None,
    cameras: tuple[str, ...] | None = None,
    image_size: tuple[int, int] | None = None,
    physics: str | None = None,
    seed: int | None = None,
    render: RenderConfig | None = None,
    variation: int | None = None,
) -> control.Environment:
    """A dm_control ``Environment`` for ``task``; unset settings take its suite's defaults.

    The settings are the fields of :class:`EnvConfig` (ALOHA's defaults: ``mode="joint"``,
    ``control_hz=50``, ``cameras=("top",)``, ``image_size=(480, 640)``, ``physics="act2023"``,
    the scene's own look; the Panda suite's: 20 Hz joint control, the four RLBench cameras at
    128x128). ``env.task.progress`` holds the stage, success and strict success.
    """
    config = EnvConfig(
        task,
        mode=mode,
        control_hz=control_hz,
        cameras=cameras,
        image_size=image_size,
        physics=physics,
        render=RenderConfig() if render is None else render,
        seed=seed,
        variation=variation,
    )
    return make(config)


def __getattr__(name: str) -> Any:
    """``ALL_TASKS`` (the ALOHA tasks) and ``GLUnavailableError``, resolved on first use."""
    if name == "ALL_TASKS":
        return SUITES["aloha"].tasks
    if name == "GLUnavailableError":
        from aloha_gpa.envs.rendering import GLUnavailableError

        return GLUnavailableError
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ALL_TASKS",
    "GYM_IDS",
    "PANDA_GYM_IDS",
    "SUITES",
    "EnvConfig",
    "GLUnavailableError",
    "RenderConfig",
    "Stage",
    "Suite",
    "load",
    "make",
    "register_gym_envs",
    "suite_of",
]
