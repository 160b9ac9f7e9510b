"""What every Panda task shares: the task-definition interface and the dm_control ``Task``.

A task is one file with a :class:`TaskDefinition`: the objects it adds to the scene, a seeded
sampler for each variation, its language descriptions, its success test and its waypoint script.
:class:`PandaTask` turns one into a dm_control task with joint-position control of the 7 arm
joints plus a gripper command, and the observations of the issue (RGB-D, point clouds, camera
matrices, TCP pose, joint state, RLBench's ``low_dim_state``).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np
from dm_control.suite import base
from dm_env import specs

from aloha_gpa.envs.config import EnvConfig
from aloha_gpa.envs.panda import cameras as camera_geometry
from aloha_gpa.envs.panda.constants import ARM_JOINTS, FINGER_OPEN, HOME_QPOS, MAX_KEYFRAMES
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.rendering import CameraRig

COLORS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("red", (1.0, 0.0, 0.0)),
    ("maroon", (0.5, 0.0, 0.0)),
    ("lime", (0.0, 1.0, 0.0)),
    ("green", (0.0, 0.5, 0.0)),
    ("blue", (0.0, 0.0, 1.0)),
    ("navy", (0.0, 0.0, 0.5)),
    ("yellow", (1.0, 1.0, 0.0)),
    ("cyan", (0.0, 1.0, 1.0)),
    ("magenta", (1.0, 0.0, 1.0)),
    ("silver", (0.75, 0.75, 0.75)),
    ("gray", (0.5, 0.5, 0.5)),
    ("orange", (1.0, 0.5, 0.0)),
    ("olive", (0.5, 0.5, 0.0)),
    ("purple", (0.5, 0.0, 0.5)),
    ("teal", (0.0, 0.5, 0.5)),
    ("azure", (0.0, 0.5, 1.0)),
    ("violet", (0.5, 0.0, 1.0)),
    ("rose", (1.0, 0.0, 0.5)),
    ("black", (0.0, 0.0, 0.0)),
    ("white", (1.0, 1.0, 1.0)),
)
"""RLBench's 20 colours (``rlbench/const.py``), in its order."""


def time_channel(keyframes_done: int | np.ndarray) -> float | np.ndarray:
    """PerAct's timestep input ``(1 - k / (L - 1)) * 2 - 1`` (L = 25): 1 before the first keyframe,
    -1 after 24; ``k`` counts the keyframes reached so far (the index of the one to predict next)."""
    return (1.0 - np.asarray(keyframes_done) / (MAX_KEYFRAMES - 1)) * 2.0 - 1.0


def top_down_quaternion(yaw: float = 0.0) -> np.ndarray:
    """A TCP orientation pointing straight down (roll 180 deg), turned by ``yaw`` about world z."""
    quat = np.empty(4)
    mujoco.mju_euler2Quat(quat, [np.pi, 0.0, -yaw], "xyz")
    return quat


class TaskDefinition(abc.ABC):
    """One Panda task: scene objects, a sampler, descriptions, success and a waypoint script.

    Class attributes: ``name`` (the task name), ``variation_count``, ``success_variant`` (which
    RLBench fork's success condition this mirrors, in words) and ``initial_gripper_open``.
    Instances keep the current episode's choices (set by :meth:`initialize`).
    """

    name: ClassVar[str]
    variation_count: ClassVar[int]
    success_variant: ClassVar[str]
    initial_gripper_open: ClassVar[bool] = True

    @abc.abstractmethod
    def add_objects(self, spec: mujoco.MjSpec) -> None:
        """Add this task's bodies to the scene (every object any variation needs)."""

    @abc.abstractmethod
    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        """Place the objects and colour them for ``variation`` (the robot is already at home)."""

    @abc.abstractmethod
    def descriptions(self, variation: int) -> tuple[str, ...]:
        """RLBench-style phrasings of the instruction for ``variation`` (first: the canonical one)."""

    @abc.abstractmethod
    def success(self, physics: PandaPhysics) -> bool:
        """Whether the current state solves the episode's variation."""

    @abc.abstractmethod
    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        """The script for the current episode (computed from the initial scene)."""


@dataclass
class Progress:
    """Episode bookkeeping in the shape the gymnasium adapter reads (one stage: success)."""

    stage: int = 0
    max_stage: int = 0

    @property
    def success(self) -> bool:
        return self.max_stage == 1

    @property
    def strict_success(self) -> bool:
        return self.success


class PandaTask(base.Task):
    """A Panda task under joint-position control at 20 Hz.

    Action (8,): target positions of the 7 arm joints and a gripper command (1 open .. 0 closed),
    reached by a linear ramp over the control step (:meth:`PandaPhysics.command`).
    The task owns its episode state and its RNG (dm_control's rule): :meth:`begin_episode` picks
    the next episode's seed and variation, and ``variation`` (that choice, else ``config.variation``,
    else drawn from the task's RNG) and ``description`` describe the running episode.
    ``keyframe_index`` (set by the keyframe layer) feeds the time channel of ``low_dim_state``.
    """

    def __init__(self, config: EnvConfig, definition: TaskDefinition, random: int | None = None) -> None:
        super().__init__(random=random)
        self.config = config
        self.definition = definition
        self.variation = 0
        self.description = ""
        self.keyframe_index = 0
        self.render_images = True
        self.progress = Progress()
        self._rig: CameraRig | None = None
        self._next_variation: int | None = None

    def begin_episode(self, seed: int | None = None, variation: int | None = None) -> None:
        """Choose the next episode (the one ``env.reset()`` starts): ``seed`` reseeds the task's RNG
        (``None``: it goes on), ``variation`` fixes that episode's variation (``None``: the config's,
        else drawn). The scripted recording and the keyframe environment both start episodes so."""
        count = self.definition.variation_count
        if variation is not None and not 0 <= variation < count:
            raise ValueError(f"variation: expected None or an integer in [0, {count}), got {variation!r}")
        if seed is not None:
            self.random.seed(seed)
        self._next_variation = variation

    def initialize_episode(self, physics: PandaPhysics) -> None:
        physics.data.qpos[physics.arm_qpos_index] = HOME_QPOS
        physics.data.qvel[:] = 0.0
        fingers = FINGER_OPEN if self.definition.initial_gripper_open else 0.0
        physics.data.qpos[physics.finger_qpos_index] = fingers
        physics.data.ctrl[:7] = HOME_QPOS
        physics.data.ctrl[7:9] = fingers
        variation = self.config.variation if self._next_variation is None else self._next_variation
        self._next_variation = None  # for this episode only
        if variation is None:
            variation = int(self.random.randint(self.definition.variation_count))
        self.variation = variation
        self.definition.initialize(physics, self.random, variation)
        self.description = self.definition.descriptions(variation)[0]
        self.keyframe_index = 0
        self.progress = Progress()
        physics.forward()

    def action_spec(self, physics: PandaPhysics) -> specs.BoundedArray:
        model = physics.model.ptr
        low = [model.joint(name).range[0] for name in ARM_JOINTS] + [0.0]
        high = [model.joint(name).range[1] for name in ARM_JOINTS] + [1.0]
        return specs.BoundedArray((8,), np.float64, np.array(low), np.array(high), name="action")

    def before_step(self, action: np.ndarray, physics: PandaPhysics) -> None:
        action = np.asarray(action, dtype=float)
        ctrl = physics.data.ctrl.copy()
        ctrl[:7] = action[:7]
        ctrl[7:9] = FINGER_OPEN * float(np.clip(action[7], 0.0, 1.0))
        physics.command(ctrl)  # ramped to over the control step (a first-order hold)

    def after_step(self, physics: PandaPhysics) -> None:
        self.progress.stage = int(self.definition.success(physics))
        self.progress.max_stage = max(self.progress.max_stage, self.progress.stage)

    def get_reward(self, physics: PandaPhysics) -> float:
        return float(self.progress.stage)

    def low_dim_state(self, physics: PandaPhysics) -> np.ndarray:
        """RLBench's proprio ``[gripper_open, finger1, finger2, t]`` (t: :func:`time_channel`)."""
        return np.array(
            [physics.gripper_open(), *physics.finger_positions(), time_channel(self.keyframe_index)]
        )

    def get_observation(self, physics: PandaPhysics) -> dict:
        observation = {
            "tcp_pose": physics.tcp_pose(),
            "joint_positions": physics.joint_positions(),
            "joint_velocities": physics.joint_velocities(),
            "gripper_open": np.array([physics.gripper_open()]),
            "finger_positions": physics.finger_positions(),
            "low_dim_state": self.low_dim_state(physics),
        }
        if self.render_images and self.config.cameras:
            observation.update(self.camera_observation(physics))
        return observation

    def camera_frames(self, physics: PandaPhysics) -> dict[str, dict[str, np.ndarray]]:
        """``rgb``, ``depth``, ``intrinsics`` and ``extrinsics`` per camera (what a file stores)."""
        if self._rig is None:
            self._rig = CameraRig(
                physics.model.ptr, self.config.cameras, self.config.image_size, self.config.render
            )
        model, data = physics.model.ptr, physics.data.ptr
        cameras, size = self.config.cameras, self.config.image_size
        return {
            "rgb": self._rig.render(data),
            "depth": self._rig.render_depth(data),
            "intrinsics": {camera: camera_geometry.intrinsics(model, camera, size) for camera in cameras},
            "extrinsics": {camera: camera_geometry.extrinsics(data, camera) for camera in cameras},
        }

    def camera_observation(self, physics: PandaPhysics) -> dict[str, dict[str, np.ndarray]]:
        """:meth:`camera_frames` plus each camera's world-frame ``point_cloud`` (NaN background)."""
        frames = self.camera_frames(physics)
        far = camera_geometry.far_plane(physics.model.ptr)
        frames["point_cloud"] = {
            camera: camera_geometry.depth_to_points(
                depth, frames["intrinsics"][camera], frames["extrinsics"][camera], far
            )
            for camera, depth in frames["depth"].items()
        }
        return frames

    def close(self) -> None:
        """Release the renderer."""
        if self._rig is not None:
            self._rig.close()
            self._rig = None
