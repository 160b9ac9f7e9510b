"""The Panda keyframe suite: a Franka Panda on a table, eight RLBench-like tasks in MuJoCo.

This package's ``__init__`` only describes the suite (``SUITE``, plain values); the scene (built
with ``MjSpec`` over the ``gymnasium-robotics`` Panda assets), the tasks and the motion layer load
when an environment is built (``loading.build``).
"""

from aloha_gpa.envs.panda import constants
from aloha_gpa.envs.suite import Stage, Suite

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

__all__ = ["SUITE"]
