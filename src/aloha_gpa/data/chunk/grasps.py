"""Grasp events: when each gripper closes, and where it was, from any ACT-format episode.

An event is a step at which an arm's commanded gripper (``/action`` column 6 or 13, 0 closed,
1 open) falls from above to at most :data:`CLOSE_THRESHOLD`, i.e. from open to closed. Its pose
is the ``gripper_link`` pose from forward kinematics of the recorded ``qpos`` in the MuJoCo model:
position (3) and the 6-D rotation (the first two columns of the rotation matrix, Zhou et al.).
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np

from aloha_gpa.envs.aloha.constants import (
    ARM_JOINTS,
    ARMS,
    FINGER_JOINTS,
    GRIPPER_COLUMNS,
    gripper_body,
    joint_name,
    unnormalize_gripper_position,
)
from aloha_gpa.envs.aloha.physics import scene_path
from aloha_gpa.geometry import POSE_SIZE, rotation_6d

CLOSE_THRESHOLD = 0.5
"""Normalised gripper command at which a closing gripper counts as closed."""


def grasp_events(action: np.ndarray) -> dict[str, np.ndarray]:
    """Per arm, the steps at which the commanded gripper goes from open to closed: (n,) int64."""
    action = np.asarray(action)
    events = {}
    for arm, column in GRIPPER_COLUMNS.items():
        command = action[:, column]
        closing = (command[:-1] > CLOSE_THRESHOLD) & (command[1:] <= CLOSE_THRESHOLD)
        events[arm] = np.flatnonzero(closing).astype(np.int64) + 1
    return events


class GripperKinematics:
    """Forward kinematics of both ViperX arms in the (joint-space) ALOHA model."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_path(scene_path("transfer_cube", "joint"))
        self.data = mujoco.MjData(self.model)

    @cached_property
    def _addresses(self) -> dict[str, np.ndarray]:
        joints = (*ARM_JOINTS, *FINGER_JOINTS)
        return {
            arm: np.array([self.model.joint(joint_name(arm, j)).qposadr[0] for j in joints]) for arm in ARMS
        }

    def gripper_pose(self, qpos: np.ndarray, arm: str) -> np.ndarray:
        """Pose (position + 6-D rotation, (9,)) of ``arm``'s ``gripper_link`` for a 14-D qpos."""
        qpos = np.asarray(qpos, dtype=np.float64)
        for side in ARMS:
            start = ARMS.index(side) * (len(ARM_JOINTS) + 1)
            finger = unnormalize_gripper_position(qpos[start + len(ARM_JOINTS)])
            values = [*qpos[start : start + len(ARM_JOINTS)], finger, -finger]
            self.data.qpos[self._addresses[side]] = values
        mujoco.mj_kinematics(self.model, self.data)
        body = self.data.body(gripper_body(arm))
        return np.concatenate([body.xpos, rotation_6d(body.xmat)])

    def event_poses(self, qpos: np.ndarray, events: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Per arm, the gripper pose at each event step: (n, 9)."""
        return {
            arm: np.array([self.gripper_pose(qpos[step], arm) for step in steps]).reshape(-1, POSE_SIZE)
            for arm, steps in events.items()
        }
