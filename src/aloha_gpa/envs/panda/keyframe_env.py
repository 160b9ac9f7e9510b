"""The keyframe environment: one action is RVT's next keyframe, executed by IK and the motion layer.

``gymnasium.make("aloha_gpa/Panda-OpenDrawer-v0")`` (one id per task). The action is the 9-D
``[x, y, z, qw, qx, qy, qz, gripper_open, ignore_collisions]`` (TCP pose, quaternion wxyz, as in
the rest of the library; xyz clipped to the workspace cube, as RVT's planner wrapper does). Each
step moves the arm there (a straight TCP line when ``ignore_collisions`` is set, else a path
checked against the scene), brings it to rest, then sets the gripper (RLBench's
``MoveArmThenGripper``). An episode ends on success (checked at every physics-control step of the
move, as RLBench does), after ``MAX_KEYFRAMES`` steps, or when a move fails: an unreachable pose
or no collision-free path ends it as a failure with the reason in ``info["failure"]``.

``reset(seed=s, options={"variation": v})`` gives exactly the initial scene of the demo recorded
with seed ``s`` and variation ``v`` (the option applies to that episode; without it the variation
is the constructor's, or drawn from the seed). Point clouds are NaN where a pixel sees no
geometry, so their space is a :class:`PointCloudBox`, a Box that also contains NaN.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from aloha_gpa.envs.config import EnvConfig, RenderConfig
from aloha_gpa.envs.panda.constants import MAX_KEYFRAMES
from aloha_gpa.envs.panda.motion import MotionController, MotionError, Waypoint
from aloha_gpa.envs.rendering import CameraRig
from aloha_gpa.geometry import SCENE_BOUNDS

LOW_DIM_KEYS = {
    "tcp_pose": 7,
    "joint_positions": 7,
    "joint_velocities": 7,
    "gripper_open": 1,
    "finger_positions": 2,
    "low_dim_state": 4,
}
"""The low-dimensional observation entries and their widths."""


class PointCloudBox(spaces.Box):
    """A float Box whose points may also be NaN: the background of a camera's point cloud."""

    def contains(self, x: Any) -> bool:
        x = np.asarray(x)
        if x.shape != self.shape or not np.can_cast(x.dtype, self.dtype):
            return False
        inside = (x >= self.low) & (x <= self.high)
        return bool(np.all(inside | np.isnan(x)))


def action_space() -> spaces.Box:
    """RVT's 9-D keyframe action: position in the workspace cube, a quaternion, two flags."""
    low = np.array([*SCENE_BOUNDS[:3], -1, -1, -1, -1, 0, 0], dtype=np.float64)
    high = np.array([*SCENE_BOUNDS[3:], 1, 1, 1, 1, 1, 1], dtype=np.float64)
    return spaces.Box(low, high, dtype=np.float64)


def observation_space(cameras: tuple[str, ...], image_size: tuple[int, int]) -> spaces.Dict:
    """The keyframe observation: low-dim entries plus per-camera images, clouds and matrices."""
    height, width = image_size
    fields: dict[str, spaces.Space] = {
        key: spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)
        for key, size in LOW_DIM_KEYS.items()
    }
    if cameras:

        def per_camera(space: spaces.Space) -> spaces.Dict:
            return spaces.Dict(dict.fromkeys(cameras, space))

        fields["rgb"] = per_camera(spaces.Box(0, 255, (height, width, 3), np.uint8))
        fields["depth"] = per_camera(spaces.Box(0, np.inf, (height, width), np.float32))
        fields["point_cloud"] = per_camera(PointCloudBox(-np.inf, np.inf, (height, width, 3), np.float32))
        fields["intrinsics"] = per_camera(spaces.Box(-np.inf, np.inf, (3, 3), np.float64))
        fields["extrinsics"] = per_camera(spaces.Box(-np.inf, np.inf, (4, 4), np.float64))
    return spaces.Dict(fields)


class KeyframeEnv(gymnasium.Env):
    """A Panda task acted on by keyframes (see the module docstring).

    ``info``: ``is_success``, ``description`` (the variation's first phrasing), ``descriptions``,
    ``variation``, ``keyframe`` (steps taken), ``failure`` (``""`` unless a move failed).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        task: str,
        *,
        cameras: tuple[str, ...] | None = None,
        image_size: tuple[int, int] | None = None,
        render: RenderConfig | None = None,
        variation: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r}; allowed: [None, 'rgb_array']")
        self.config = EnvConfig(
            task,
            cameras=cameras,
            image_size=image_size,
            render=RenderConfig.fast() if render is None else render,
            variation=variation,
        )
        self.render_mode = render_mode
        self._env = self.config.suite.build(self.config)
        self._env.task.render_images = False  # images only at keyframes, not at every motion step
        self._controller = MotionController(self._env)
        self.action_space = action_space()
        self.observation_space = observation_space(self.config.cameras, self.config.image_size)
        self._keyframes = 0
        self._failure = ""
        self._viewer: CameraRig | None = None

    @property
    def dm_control_env(self):
        """The continuous dm_control environment underneath."""
        return self._env

    def _observation(self) -> dict[str, Any]:
        task, physics = self._env.task, self._env.physics
        observation = dict(task.get_observation(physics))
        if self.config.cameras:
            observation.update(task.camera_observation(physics))
        return observation

    def _info(self) -> dict[str, Any]:
        task = self._env.task
        return {
            "is_success": task.progress.success,
            "description": task.description,
            "descriptions": task.definition.descriptions(task.variation),
            "variation": task.variation,
            "keyframe": self._keyframes,
            "failure": self._failure,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode; ``seed`` seeds the scene, ``options["variation"]`` picks the variation."""
        super().reset(seed=seed)
        self._env.task.begin_episode(seed, (options or {}).get("variation"))  # for this episode only
        self._env.reset()
        self._controller.reset()
        self._keyframes, self._failure = 0, ""
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (9,) or not np.all(np.isfinite(action)):
            raise ValueError(
                f"action: expected 9 finite numbers [x y z qw qx qy qz open ignore], got {action}"
            )
        if np.linalg.norm(action[3:7]) < 1e-6:
            raise ValueError("action: the quaternion (entries 3..6) must be non-zero")
        action[:3] = np.clip(action[:3], SCENE_BOUNDS[:3], SCENE_BOUNDS[3:])
        try:
            self._controller.execute(Waypoint.from_action(action))
        except MotionError as error:
            self._failure = str(error)
        self._keyframes += 1
        self._env.task.keyframe_index = self._keyframes
        info = self._info()
        terminated = info["is_success"] or bool(self._failure)
        truncated = not terminated and self._keyframes >= MAX_KEYFRAMES
        return self._observation(), float(info["is_success"]), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The ``front`` camera's image of the current state (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        if self._viewer is None:
            model = self._env.physics.model.ptr
            self._viewer = CameraRig(model, ("front",), self.config.image_size, self.config.render)
        return self._viewer.render(self._env.physics.data.ptr)["front"]

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
        self._env.task.close()
