"""The Panda keyframe suite: a Franka Panda on a table, RLBench-like tasks (eleven of its 18) in MuJoCo.

This package's ``__init__`` only describes the suite (``SUITE``, plain values, and where each
task's definition lives); the scene (built with ``MjSpec`` over the ``gymnasium-robotics`` Panda
assets), the tasks and the motion layer load when an environment is built (``loading.build``).
:func:`register_task` adds a task defined outside this package (docs/extending.md).
"""

import dataclasses

from aloha_gpa.envs.panda import constants
from aloha_gpa.envs.suite import SUITES, Stage, Suite

TASK_DEFINITIONS = {
    "open_drawer": "aloha_gpa.envs.panda.tasks.open_drawer:OpenDrawer",
    "slide_block_to_color_target": "aloha_gpa.envs.panda.tasks.slide_block:SlideBlockToColorTarget",
    "push_buttons": "aloha_gpa.envs.panda.tasks.push_buttons:PushButtons",
    "stack_blocks": "aloha_gpa.envs.panda.tasks.stack_blocks:StackBlocks",
    "close_jar": "aloha_gpa.envs.panda.tasks.close_jar:CloseJar",
    "meat_off_grill": "aloha_gpa.envs.panda.tasks.meat_off_grill:MeatOffGrill",
    "turn_tap": "aloha_gpa.envs.panda.tasks.turn_tap:TurnTap",
    "insert_onto_square_peg": "aloha_gpa.envs.panda.tasks.insert_peg:InsertOntoSquarePeg",
    "reach_and_drag": "aloha_gpa.envs.panda.tasks.reach_and_drag:ReachAndDrag",
    "light_bulb_in": "aloha_gpa.envs.panda.tasks.light_bulb_in:LightBulbIn",
    "stack_cups": "aloha_gpa.envs.panda.tasks.stack_cups:StackCups",
}
"""Task name -> ``module:class`` of its :class:`TaskDefinition` (one file per task)."""

SUITE = Suite(
    name="panda",
    tasks=constants.TASKS,
    modes=("joint",),
    cameras=constants.CAMERAS,
    default_cameras=constants.CAMERAS,
    control_rates=(constants.CONTROL_HZ,),
    default_image_size=constants.IMAGE_SIZE,
    physics_profiles=("default",),
    state_sizes={"joint": 9},
    action_sizes={"joint": 8},
    episode_duration_s=constants.EPISODE_DURATION_S,
    stages={task: (Stage(1, "success", text),) for task, text in constants.SUCCESS.items()},
    builder="aloha_gpa.envs.panda.loading:build",
    variations=constants.VARIATIONS,
)
"""The Panda suite's description."""


def register_task(name: str, definition: str, *, variations: int, success: str) -> None:
    """Add a task to the Panda suite: ``definition`` is the ``"module:Class"`` of its
    :class:`~aloha_gpa.envs.panda.task.TaskDefinition`, ``variations`` how many it has, ``success``
    its stage's description. Afterwards ``EnvConfig``, ``envs.load``, the keyframe environment
    (``aloha_gpa/Panda-<Task>-v0``), recording and evaluation take it like the built-in ones."""
    global SUITE
    if name in {task for suite in SUITES.values() for task in suite.tasks}:
        raise ValueError(f"register_task: a task named {name!r} exists already")
    if ":" not in definition:
        raise ValueError(f"definition: expected 'module:Class', got {definition!r}")
    if not isinstance(variations, int) or variations < 1:
        raise ValueError(f"variations: expected an integer >= 1, got {variations!r}")
    from aloha_gpa.envs.registration import register_panda_gym_env

    TASK_DEFINITIONS[name] = definition
    suite = SUITES["panda"]
    SUITE = dataclasses.replace(
        suite,
        tasks=(*suite.tasks, name),
        stages={**suite.stages, name: (Stage(1, "success", success),)},
        variations={**suite.variations, name: variations},
    )
    SUITES.replace(SUITE)
    register_panda_gym_env(name)


__all__ = ["SUITE", "TASK_DEFINITIONS", "register_task"]
