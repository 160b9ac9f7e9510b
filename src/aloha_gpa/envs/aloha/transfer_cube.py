"""Cube transfer: the right arm picks the red cube up and hands it to the left arm.

Reward stages (ACT's, from unordered contact pairs):
  1 the right gripper's finger touches the cube;
  2 it does and the cube is off the table (lifted);
  3 the left gripper's finger touches the cube (transfer attempted);
  4 it does and the cube is off the table (transferred).
Strict success: the cube is held by the left gripper alone (no right-arm geom touches it) and is
off the table for ``STRICT_HOLD_S`` seconds; the legacy rule also counts a two-handed grasp.
"""

from __future__ import annotations

import numpy as np

from aloha_gpa.envs.aloha.base import AlohaTask, Contacts, pair
from aloha_gpa.envs.aloha.constants import TABLE_GEOM, TRANSFER_CUBE_RANGES, finger_geom

CUBE_GEOM = "red_box"
LEFT_FINGER = finger_geom("left", "left")
RIGHT_FINGER = finger_geom("right", "right")
RIGHT_ARM_PREFIX = "vx300s_right/"
IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


class TransferCubeTask(AlohaTask):
    """Bimanual cube transfer (ACT's ``sim_transfer_cube``)."""

    name = "transfer_cube"

    def sample_env_state(self) -> np.ndarray:
        """Cube position uniform in ``TRANSFER_CUBE_RANGES``, identity orientation."""
        low, high = np.array(TRANSFER_CUBE_RANGES["box"]).T
        return np.concatenate([self.random.uniform(low, high), IDENTITY_QUAT])

    def stage(self, contacts: Contacts) -> int:
        touch_right = pair(CUBE_GEOM, RIGHT_FINGER) in contacts
        touch_left = pair(CUBE_GEOM, LEFT_FINGER) in contacts
        on_table = pair(CUBE_GEOM, TABLE_GEOM) in contacts
        if touch_left:
            return 3 if on_table else 4
        if touch_right:
            return 1 if on_table else 2
        return 0

    def strict_condition(self, contacts: Contacts) -> bool:
        cube_contacts = {next(iter(p - {CUBE_GEOM})) for p in contacts if CUBE_GEOM in p}
        touched_by_right_arm = any(g.startswith(RIGHT_ARM_PREFIX) for g in cube_contacts)
        return LEFT_FINGER in cube_contacts and TABLE_GEOM not in cube_contacts and not touched_by_right_arm
