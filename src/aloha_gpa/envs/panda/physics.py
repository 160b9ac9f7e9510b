"""The Panda ``Physics``: named questions about the arm, the gripper and contacts.

As in dm_control's suite, the Physics knows *what is*; task definitions decide what it means.
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco

from aloha_gpa.envs.panda.constants import (
    ARM_BODIES,
    ARM_JOINTS,
    FINGER_JOINTS,
    FINGER_OPEN,
    GRIPPER_OPEN_THRESHOLD,
)

ARM_ACTUATORS = 7
"""The first 7 actuators drive the arm joints (the last two the fingers)."""


class PandaPhysics(dm_mujoco.Physics):
    """Physics of a Panda scene, with index arrays looked up once per model.

    Arm controls set with :meth:`command` are reached by a first-order hold: over the next
    :meth:`step` call's physics steps the servo targets move linearly from the previous command,
    as a robot's joint interpolator does. With a step change instead, the stiff servos would
    catch up within a few milliseconds and sit still until the next control step, so the joint
    velocities sampled at 20 Hz would read near zero in the middle of a move.
    """

    _hold_from: np.ndarray | None = None

    def command(self, ctrl: np.ndarray) -> None:
        """New actuator targets: the arm's ramped to over the next :meth:`step` call, the fingers' at once."""
        self._hold_from = self.data.ctrl.copy()
        self.data.ctrl[:] = ctrl

    def step(self, nstep: int = 1) -> None:
        if self._hold_from is None:
            super().step(nstep)
            return
        start, target = self._hold_from[:ARM_ACTUATORS], self.data.ctrl[:ARM_ACTUATORS].copy()
        self._hold_from = None
        for substep in range(1, nstep + 1):
            self.data.ctrl[:ARM_ACTUATORS] = start + (target - start) * (substep / nstep)
            super().step(1)

    @cached_property
    def arm_qpos_index(self) -> np.ndarray:
        return np.array([self.model.ptr.joint(n).qposadr[0] for n in ARM_JOINTS])

    @cached_property
    def arm_dof_index(self) -> np.ndarray:
        return np.array([self.model.ptr.joint(n).dofadr[0] for n in ARM_JOINTS])

    @cached_property
    def finger_qpos_index(self) -> np.ndarray:
        return np.array([self.model.ptr.joint(n).qposadr[0] for n in FINGER_JOINTS])

    @cached_property
    def robot_body_ids(self) -> frozenset[int]:
        return frozenset(self.model.ptr.body(name).id for name in ARM_BODIES)

    @cached_property
    def finger_body_ids(self) -> tuple[int, int]:
        return (self.model.ptr.body("panda0_leftfinger").id, self.model.ptr.body("panda0_rightfinger").id)

    def joint_positions(self) -> np.ndarray:
        """The 7 arm joint positions (this model's values, see ``HOME_QPOS``)."""
        return self.data.qpos[self.arm_qpos_index].copy()

    def joint_velocities(self) -> np.ndarray:
        """The 7 arm joint velocities (rad/s): what PerAct's keyframe heuristic reads."""
        return self.data.qvel[self.arm_dof_index].copy()

    def finger_positions(self) -> np.ndarray:
        """The two finger joint positions (0 closed .. 0.04 m open), clipped as RLBench's."""
        return np.clip(self.data.qpos[self.finger_qpos_index], 0.0, FINGER_OPEN)

    def gripper_open(self) -> float:
        """1.0 when the first finger is over 95% open (RLBench's rule), else 0.0."""
        return float(self.finger_positions()[0] / FINGER_OPEN > GRIPPER_OPEN_THRESHOLD)

    def tcp_pose(self) -> np.ndarray:
        """The TCP site's position and quaternion (wxyz): (7,)."""
        site = self.model.ptr.site("tcp").id
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[site])
        return np.concatenate([self.data.site_xpos[site], quat])

    def body_position(self, name: str) -> np.ndarray:
        return self.data.ptr.body(name).xpos.copy()

    def body_quaternion(self, name: str) -> np.ndarray:
        return self.data.ptr.body(name).xquat.copy()

    def joint_value(self, name: str) -> float:
        return float(self.data.ptr.joint(name).qpos[0])

    def touching(self, body_ids: set[int] | frozenset[int], other_ids: set[int] | frozenset[int]) -> bool:
        """Whether any contact joins a geom of ``body_ids`` and one of ``other_ids``."""
        geom_body = self.model.geom_bodyid
        for contact in self.data.contact[: self.data.ncon]:
            a, b = geom_body[contact.geom1], geom_body[contact.geom2]
            if (a in body_ids and b in other_ids) or (b in body_ids and a in other_ids):
                return True
        return False

    def grasped_bodies(self) -> set[int]:
        """Bodies (not the robot's) touched by both fingers: what the gripper holds."""
        geom_body = self.model.geom_bodyid
        left, right = self.finger_body_ids
        touched: dict[int, set[int]] = {left: set(), right: set()}
        for contact in self.data.contact[: self.data.ncon]:
            a, b = geom_body[contact.geom1], geom_body[contact.geom2]
            for finger, other in ((a, b), (b, a)):
                if finger in touched and other not in self.robot_body_ids:
                    touched[finger].add(int(other))
        return touched[left] & touched[right]

    def nothing_grasped(self) -> bool:
        """RLBench's ``NothingGrasped``: the gripper holds no object."""
        return not self.grasped_bodies()
