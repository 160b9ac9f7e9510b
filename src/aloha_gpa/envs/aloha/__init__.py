"""The ALOHA suite: bimanual ViperX arms on dm_control, cube transfer and insertion.

This package's ``__init__`` only describes the suite (``SUITE``, plain values); the scene, the
Tasks and the controllers load when an environment is built (``loading.build``).
"""

from aloha_gpa.envs.aloha import constants
from aloha_gpa.envs.aloha.profiles import PROFILES
from aloha_gpa.envs.aloha.stages import STAGES
from aloha_gpa.envs.suite import Suite

SUITE = Suite(
    name="aloha",
    tasks=constants.TASKS,
    modes=constants.MODES,
    cameras=constants.CAMERAS,
    default_cameras=constants.DEFAULT_CAMERAS,
    control_rates=constants.CONTROL_RATES,
    default_image_size=constants.DEFAULT_IMAGE_SIZE,
    physics_profiles=tuple(PROFILES),
    state_sizes=dict.fromkeys(constants.MODES, constants.STATE_SIZE),
    action_sizes=constants.ACTION_SIZES,
    episode_duration_s=constants.EPISODE_DURATION_S,
    stages=STAGES,
    builder="aloha_gpa.envs.aloha.loading:build",
)
"""The ALOHA suite's description."""

__all__ = ["SUITE"]
