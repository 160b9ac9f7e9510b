"""How an action vector drives the robot: joint position targets or end-effector mocap poses."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from aloha_gpa.envs.aloha.constants import (
    ACTION_SIZES,
    ARM_JOINTS,
    ARMS,
    EE_MAX_ANGULAR_SPEED,
    EE_MAX_SPEED,
    EE_WORKSPACE_HEIGHT,
    GRIPPER_POSITION_CLOSE,
    MOCAP_START_POSE,
    START_ARM_POSE,
    joint_name,
    unnormalize_gripper_position,
)
from aloha_gpa.envs.aloha.physics import AlohaPhysics


class JointController:
    """14-D action: per arm 6 absolute joint targets + 1 normalised gripper (0 closed, 1 open).

    The gripper value becomes the finger pair's position targets ``[g, -g]``; the 16 position
    actuators of the joint scenes do the rest.
    """

    action_size = ACTION_SIZES["joint"]
    mode = "joint"
    observation_sizes: ClassVar[dict[str, int]] = {}
    """Observations beyond the common ones: none."""

    def reset(self, physics: AlohaPhysics) -> None:
        """Arms to the start pose, actuators holding it."""
        physics.data.qpos[: physics.robot_qpos_size] = START_ARM_POSE * len(ARMS)
        physics.data.ctrl[:] = START_ARM_POSE * len(ARMS)

    def apply(self, action: np.ndarray, physics: AlohaPhysics) -> None:
        """Write the actuator controls for ``action``."""
        ctrl = []
        for arm_action in np.split(action, len(ARMS)):
            finger = unnormalize_gripper_position(arm_action[-1])
            ctrl.extend([*arm_action[:-1], finger, -finger])
        physics.set_control(np.asarray(ctrl))

    def bounds(self, physics: AlohaPhysics) -> tuple[np.ndarray, np.ndarray]:
        """Joint ranges read from the model; gripper [0, 1]."""
        low, high = [], []
        for arm in ARMS:
            for joint in ARM_JOINTS:
                joint_low, joint_high = physics.named.model.jnt_range[joint_name(arm, joint)]
                low.append(joint_low)
                high.append(joint_high)
            low.append(0.0)
            high.append(1.0)
        return np.array(low), np.array(high)

    def observe(self, physics: AlohaPhysics) -> dict[str, np.ndarray]:
        """Nothing beyond the common observations."""
        return {}


def step_towards(
    position: np.ndarray, quat: np.ndarray, target: np.ndarray, max_distance: float, max_angle: float
) -> tuple[np.ndarray, np.ndarray]:
    """Move a pose towards ``target`` (xyz + wxyz) by at most ``max_distance`` and ``max_angle``."""
    delta = target[:3] - position
    distance = float(np.linalg.norm(delta))
    if distance > max_distance:
        delta *= max_distance / distance
    target_quat = target[3:] / max(float(np.linalg.norm(target[3:])), 1e-12)
    rotation = np.empty(3)
    mujoco.mju_subQuat(rotation, target_quat, quat)  # quat * exp(rotation) = target_quat
    angle = float(np.linalg.norm(rotation))
    new_quat = quat.copy()
    mujoco.mju_quatIntegrate(new_quat, rotation, min(1.0, max_angle / angle) if angle > 0 else 0.0)
    return position + delta, new_quat


class MocapController:
    """16-D action: per arm xyz (3) + quaternion wxyz (4) of the mocap target + gripper (1).

    Each arm's ``gripper_link`` is welded to a mocap body; the action moves the mocap bodies and
    sets the four finger actuators. Targets further than ``EE_MAX_SPEED`` / ``EE_MAX_ANGULAR_SPEED``
    allow in one control period are approached over several steps (ACT's scripted motions are
    well inside these limits, so they run unchanged); quaternions need not be normalised.
    """

    action_size = ACTION_SIZES["ee"]
    mode = "ee"
    observation_sizes: ClassVar[dict[str, int]] = {
        "mocap_pose_left": 7,
        "mocap_pose_right": 7,
        "gripper_ctrl": 4,
    }
    """Observations beyond the common ones: mocap targets (xyz + wxyz) and the finger controls."""

    def __init__(self, control_hz: int) -> None:
        self.max_distance = EE_MAX_SPEED / control_hz
        self.max_angle = EE_MAX_ANGULAR_SPEED / control_hz

    def reset(self, physics: AlohaPhysics) -> None:
        """Arms to the start pose, mocap bodies on the grippers, grippers commanded closed."""
        physics.data.qpos[: physics.robot_qpos_size] = START_ARM_POSE * len(ARMS)
        for index, arm in enumerate(ARMS):
            position, quat = MOCAP_START_POSE[arm]
            physics.data.mocap_pos[index] = position
            physics.data.mocap_quat[index] = quat
        physics.data.ctrl[:] = [GRIPPER_POSITION_CLOSE, -GRIPPER_POSITION_CLOSE] * len(ARMS)

    def apply(self, action: np.ndarray, physics: AlohaPhysics) -> None:
        """Move the mocap targets and write the finger controls for ``action``."""
        ctrl = []
        data = physics.data
        for index, arm_action in enumerate(np.split(action, len(ARMS))):
            data.mocap_pos[index], data.mocap_quat[index] = step_towards(
                data.mocap_pos[index],
                data.mocap_quat[index],
                arm_action[:7],
                self.max_distance,
                self.max_angle,
            )
            finger = unnormalize_gripper_position(arm_action[7])
            ctrl.extend([finger, -finger])
        physics.set_control(np.asarray(ctrl))

    def bounds(self, physics: AlohaPhysics) -> tuple[np.ndarray, np.ndarray]:
        """xyz within the table top's footprint and up to 0.5 m above it; quaternion in [-1, 1]."""
        table_low, table_high = physics.table_bounds()
        xyz_low = np.array([table_low[0], table_low[1], table_high[2]])
        xyz_high = np.array([table_high[0], table_high[1], table_high[2] + EE_WORKSPACE_HEIGHT])
        arm_low = np.concatenate([xyz_low, -np.ones(4), [0.0]])
        arm_high = np.concatenate([xyz_high, np.ones(4), [1.0]])
        return np.tile(arm_low, len(ARMS)), np.tile(arm_high, len(ARMS))

    def observe(self, physics: AlohaPhysics) -> dict[str, np.ndarray]:
        """Mocap targets per arm (7 each) and the four finger controls."""
        return {
            "mocap_pose_left": physics.mocap_pose("left"),
            "mocap_pose_right": physics.mocap_pose("right"),
            "gripper_ctrl": physics.gripper_ctrl(),
        }


def make_controller(mode: str, control_hz: int) -> JointController | MocapController:
    """The controller for a control mode (``"joint"`` or ``"ee"``)."""
    return JointController() if mode == "joint" else MocapController(control_hz)
