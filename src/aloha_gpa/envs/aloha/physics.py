"""The ALOHA ``Physics``: loading a scene and answering named questions about its state.

Following dm_control's suite, the Physics knows *what is* (joint positions, contacts, mocap
poses); the Tasks decide what to do with it. Index arrays are looked up once per model.
"""

from __future__ import annotations

from functools import cached_property
from importlib import resources

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco

from aloha_gpa.envs.aloha.constants import (
    ARM_JOINTS,
    ARMS,
    FINGER_JOINTS,
    SCENE_FILES,
    TABLE_GEOM,
    gripper_body,
    joint_name,
    normalize_gripper_position,
    normalize_gripper_velocity,
)
from aloha_gpa.envs.aloha.profiles import PhysicsProfile


def scene_path(task: str, mode: str) -> str:
    """Path of the scene XML for ``(task, mode)`` inside the installed ``gym_aloha`` package."""
    try:
        assets = resources.files("gym_aloha") / "assets"
    except ModuleNotFoundError:
        raise RuntimeError(
            "the ALOHA scene files come from the 'gym_aloha' package, which is not installed; "
            "run: pip install gym-aloha"
        ) from None
    return str(assets / SCENE_FILES[(task, mode)])


class AlohaPhysics(dm_mujoco.Physics):
    """Physics of a bimanual ViperX scene, with the named queries the tasks need."""

    profile: PhysicsProfile

    @classmethod
    def load(cls, task: str, mode: str, profile: PhysicsProfile) -> AlohaPhysics:
        """Load the scene for ``(task, mode)`` and apply ``profile`` to its model."""
        physics = cls.from_xml_path(scene_path(task, mode))
        profile.apply(physics.model.ptr, has_mocap_weld=mode == "ee")
        physics.profile = profile
        return physics

    @cached_property
    def _arm_qpos_addresses(self) -> np.ndarray:
        """qpos addresses of the 6 arm joints and the left finger, per arm (left first): (14,)."""
        names = [joint_name(arm, j) for arm in ARMS for j in (*ARM_JOINTS, FINGER_JOINTS[0])]
        return np.array([self.model.jnt_qposadr[self.model.name2id(n, "joint")] for n in names])

    @cached_property
    def _arm_dof_addresses(self) -> np.ndarray:
        names = [joint_name(arm, j) for arm in ARMS for j in (*ARM_JOINTS, FINGER_JOINTS[0])]
        return np.array([self.model.jnt_dofadr[self.model.name2id(n, "joint")] for n in names])

    @cached_property
    def robot_qpos_size(self) -> int:
        """Number of qpos entries that belong to the two arms (the objects follow)."""
        return len(ARMS) * (len(ARM_JOINTS) + len(FINGER_JOINTS))

    @cached_property
    def _geom_names(self) -> tuple[str, ...]:
        return tuple(self.model.id2name(i, "geom") for i in range(self.model.ngeom))

    @cached_property
    def _gripper_index(self) -> list[int]:
        """Positions of the gripper entries (normalised finger) in a 14-D vector."""
        return [len(ARM_JOINTS), 2 * len(ARM_JOINTS) + 1]

    def qpos(self) -> np.ndarray:
        """Arm joint angles and normalised gripper opening, left arm first: (14,) float64."""
        values = self.data.qpos[self._arm_qpos_addresses]  # fancy indexing copies
        values[self._gripper_index] = normalize_gripper_position(values[self._gripper_index])
        return values

    def qvel(self) -> np.ndarray:
        """Arm joint velocities and normalised gripper velocity, left arm first: (14,) float64."""
        values = self.data.qvel[self._arm_dof_addresses]
        values[self._gripper_index] = normalize_gripper_velocity(values[self._gripper_index])
        return values

    def env_state(self) -> np.ndarray:
        """qpos of the free objects (cube, or peg then socket): (7,) or (14,) float64."""
        return self.data.qpos[self.robot_qpos_size :].copy()

    def set_env_state(self, object_qpos: np.ndarray) -> None:
        """Place the free objects; call inside ``reset_context`` or follow with ``forward()``."""
        self.data.qpos[self.robot_qpos_size :] = object_qpos

    def contact_pairs(self) -> set[frozenset[str]]:
        """Unordered pairs of geom names currently in contact."""
        contact = self.data.contact
        names = self._geom_names
        return {frozenset((names[a], names[b])) for a, b in zip(contact.geom1, contact.geom2, strict=True)}

    def mocap_pose(self, arm: str) -> np.ndarray:
        """Mocap target of one arm as position + quaternion (wxyz): (7,) float64."""
        index = ARMS.index(arm)
        return np.concatenate([self.data.mocap_pos[index], self.data.mocap_quat[index]])

    def gripper_ctrl(self) -> np.ndarray:
        """The four finger actuator controls of the end-effector scenes: (4,) float64."""
        return self.data.ctrl.copy()

    def gripper_pose(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and quaternion wxyz (4,) of an arm's ``gripper_link``."""
        body = gripper_body(arm)
        return self.named.data.xpos[body].copy(), self.named.data.xquat[body].copy()

    def mocap_tracking_error(self, arm: str) -> tuple[float, float]:
        """How far an arm lags its mocap target: (position error m, orientation error rad).

        The weld holds ``gripper_link`` at a fixed pose relative to the mocap body (the pose the
        two had in the model's reference configuration); the error is the gripper's distance from
        that target pose. Only meaningful in the end-effector scenes.
        """
        index = ARMS.index(arm)
        weld = self.model.eq_data[index]
        rel_pos, rel_quat = weld[3:6], weld[6:10]
        mocap_rot = np.empty(9)
        mujoco.mju_quat2Mat(mocap_rot, self.data.mocap_quat[index])
        target_pos = self.data.mocap_pos[index] + mocap_rot.reshape(3, 3) @ rel_pos
        target_quat = np.empty(4)
        mujoco.mju_mulQuat(target_quat, self.data.mocap_quat[index], rel_quat)
        position, quat = self.gripper_pose(arm)
        cosine = min(abs(float(np.dot(target_quat, quat))), 1.0)
        return float(np.linalg.norm(position - target_pos)), 2.0 * float(np.arccos(cosine))

    def table_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space (low, high) corners of the table top's bounding box: two (3,) arrays."""
        geom = self.model.name2id(TABLE_GEOM, "geom")
        center, half = self.model.geom_aabb[geom, :3], self.model.geom_aabb[geom, 3:]
        rotation = self.data.geom_xmat[geom].reshape(3, 3)
        world_center = self.data.geom_xpos[geom] + rotation @ center
        world_half = np.abs(rotation) @ half
        return world_center - world_half, world_center + world_half
