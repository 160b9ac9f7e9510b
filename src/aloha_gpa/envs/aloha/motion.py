"""Straight-line end-effector moves for the ``ee`` environments.

A small driver that moves the mocap targets in straight lines with ACT's pick orientation, as
ACT's scripted policies do; the demo and the tests use it to grasp and lift objects in the real
simulator. (The full timed scripted policies live in ``aloha_gpa.envs.aloha.scripted``.)
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control.rl import control

# Pick orientations from ACT's scripted policies: pitch each gripper 60 degrees down.
PICK_PITCH_DEG = {"left": 60.0, "right": -60.0}


def pick_quat(arm: str) -> np.ndarray:
    """ACT's pick orientation of one arm's mocap target (wxyz)."""
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 1.0, 0.0]), np.deg2rad(PICK_PITCH_DEG[arm]))
    return quat


class MocapDriver:
    """Holds both arms' mocap targets and gripper commands; ``move`` interpolates and steps."""

    def __init__(self, env: control.Environment, observation: dict[str, np.ndarray]) -> None:
        self.env = env
        self.pose = {arm: observation[f"mocap_pose_{arm}"].copy() for arm in ("left", "right")}
        self.gripper = {"left": 1.0, "right": 1.0}

    def action(self) -> np.ndarray:
        """The 16-D ee action for the current targets."""
        return np.concatenate(
            [self.pose["left"], [self.gripper["left"]], self.pose["right"], [self.gripper["right"]]]
        )

    def move(self, targets: dict[str, np.ndarray], steps: int) -> None:
        """Move the named arms to ``targets`` (xyz) in ``steps`` control steps, pitched to pick."""
        start = {arm: self.pose[arm][:3].copy() for arm in targets}
        for k in range(1, steps + 1):
            for arm, target in targets.items():
                self.pose[arm][:3] = start[arm] + (np.asarray(target) - start[arm]) * k / steps
                self.pose[arm][3:] = pick_quat(arm)
            self.env.step(self.action())

    def hold(self, steps: int) -> None:
        """Step ``steps`` times with the current targets."""
        for _ in range(steps):
            self.env.step(self.action())

    def grasp(self, targets: dict[str, np.ndarray], depth: float) -> None:
        """ACT's pick: above the objects (+8 cm), down to ``depth``, close over 50 steps."""
        self.move({arm: xyz + [0.0, 0.0, 0.08] for arm, xyz in targets.items()}, 90)
        self.move({arm: xyz + [0.0, 0.0, depth] for arm, xyz in targets.items()}, 40)
        self.hold(40)
        for arm in targets:
            self.gripper[arm] = 0.0
        self.hold(50)

    def lift(self, targets: dict[str, np.ndarray], height: float = 0.1) -> None:
        """Raise the named arms to ``height`` above ``targets`` in 50 steps."""
        self.move({arm: xyz + [0.0, 0.0, height] for arm, xyz in targets.items()}, 50)
