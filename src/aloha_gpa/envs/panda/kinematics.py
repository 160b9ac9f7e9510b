"""Forward and inverse kinematics of the Panda's TCP site, on a scratch ``MjData``.

IK is damped least squares on ``mj_jacSite`` with a null-space pull towards a posture (sub-0.1 mm
in about 5 iterations, no dependency; docs/panda.md, Motion and keyframes). It never touches the
simulation's own data.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import ARM_JOINTS, HOME_QPOS

POSITION_TOLERANCE = 1e-4
"""IK converges when the TCP is within 0.1 mm ..."""
ROTATION_TOLERANCE = np.deg2rad(0.05)
"""... and 0.05 deg of the target."""


@dataclass(frozen=True)
class IKSolution:
    """An IK result: joint positions, the remaining errors and whether they are within tolerance."""

    qpos: np.ndarray
    position_error: float
    rotation_error: float
    success: bool


def quaternion_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) taking ``current`` to ``target`` (both wxyz), in the world frame."""
    conjugate = np.empty(4)
    mujoco.mju_negQuat(conjugate, current)
    difference = np.empty(4)
    mujoco.mju_mulQuat(difference, target, conjugate)
    velocity = np.empty(3)
    mujoco.mju_quat2Vel(velocity, difference, 1.0)
    return velocity


class Kinematics:
    """FK/IK of the ``tcp`` site for one compiled Panda model."""

    def __init__(self, model: mujoco.MjModel, site: str = "tcp") -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.site = model.site(site).id
        joints = [model.joint(name) for name in ARM_JOINTS]
        self.qpos_index = np.array([j.qposadr[0] for j in joints])
        self.dof_index = np.array([j.dofadr[0] for j in joints])
        self.lower = np.array([j.range[0] for j in joints])
        self.upper = np.array([j.range[1] for j in joints])

    def forward(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and quaternion wxyz (4,) at arm joint positions ``qpos`` (7,)."""
        self.data.qpos[self.qpos_index] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # the Jacobian needs the com-based dof frames
        return self._site_pose()

    def _site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self.site])
        return self.data.site_xpos[self.site].copy(), quat

    def solve(
        self,
        position: np.ndarray,
        quaternion: np.ndarray,
        initial: np.ndarray,
        posture: np.ndarray = HOME_QPOS,
        iterations: int = 50,
        damping: float = 1e-3,
        posture_gain: float = 0.05,
    ) -> IKSolution:
        """Joint positions putting the TCP at ``position`` / ``quaternion`` (wxyz), from ``initial``.

        Each iteration solves the damped least-squares step for the 6-D pose error and adds a
        null-space step towards ``posture``; joints are clipped to their ranges.
        """
        q = np.clip(np.asarray(initial, dtype=float).copy(), self.lower, self.upper)
        jac_pos, jac_rot = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        for _ in range(iterations):
            current_pos, current_quat = self.forward(q)
            error = np.concatenate([position - current_pos, quaternion_error(quaternion, current_quat)])
            if (
                np.linalg.norm(error[:3]) < POSITION_TOLERANCE
                and np.linalg.norm(error[3:]) < ROTATION_TOLERANCE
            ):
                break
            mujoco.mj_jacSite(self.model, self.data, jac_pos, jac_rot, self.site)
            jac = np.vstack([jac_pos, jac_rot])[:, self.dof_index]
            inverse = jac.T @ np.linalg.inv(jac @ jac.T + damping * np.eye(6))
            null = np.eye(7) - np.linalg.pinv(jac) @ jac  # exact projector: posture never pulls off the pose
            q = np.clip(q + inverse @ error + posture_gain * null @ (posture - q), self.lower, self.upper)
        current_pos, current_quat = self.forward(q)
        position_error = float(np.linalg.norm(position - current_pos))
        rotation_error = float(np.linalg.norm(quaternion_error(quaternion, current_quat)))
        success = position_error < 10 * POSITION_TOLERANCE and rotation_error < 10 * ROTATION_TOLERANCE
        return IKSolution(q, position_error, rotation_error, success)
