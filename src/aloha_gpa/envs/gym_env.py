"""gymnasium adapter over the dm_control ALOHA environments."""

from __future__ import annotations

from typing import Any, ClassVar

import dm_env
import gymnasium
import numpy as np
from dm_control.rl import control
from gymnasium import spaces

from aloha_gpa.constants import DEFAULT_IMAGE_SIZE
from aloha_gpa.envs.loading import load
from aloha_gpa.envs.rendering import CameraRig, RenderConfig


def _vector(size: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)


class AlohaGymEnv(gymnasium.Env):
    """One ALOHA task behind gymnasium's API.

    Observations are the dm_control observation dict (``qpos``, ``qvel``, ``env_state``,
    ``images`` and, in ee mode, the mocap poses and gripper controls); with ``cameras=()`` the
    ``images`` key is left out, since gymnasium allows no empty Dict space. The reward is the current
    stage (0..4). ``terminated`` becomes true when the episode first reaches stage 4 (unless
    ``terminate_on_success=False``); ``truncated`` at the 8 s time limit. ``info`` holds
    ``stage``, ``max_stage``, ``is_success`` and ``is_strict_success``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str,
        *,
        mode: str = "joint",
        control_hz: int = 50,
        cameras: tuple[str, ...] = ("top",),
        image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
        physics: str = "act2023",
        render: RenderConfig | None = None,
        terminate_on_success: bool = True,
        render_mode: str | None = None,
        render_camera: str = "top",
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r}; allowed: [None, 'rgb_array']")
        self._env = load(
            task,
            mode=mode,
            control_hz=control_hz,
            cameras=cameras,
            image_size=image_size,
            physics=physics,
            render=render,
        )
        self.task_name = task
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": control_hz}
        self._viewer_rig = CameraRig(
            self._env.physics.model.ptr, (render_camera,), image_size, render or RenderConfig()
        )
        low, high = self._env.action_spec().minimum, self._env.action_spec().maximum
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float64)
        self.observation_space = self._observation_space()

    @property
    def dm_control_env(self) -> control.Environment:
        """The wrapped dm_control ``Environment``."""
        return self._env

    def _observation_space(self) -> spaces.Dict:
        task = self._env.task
        height, width = task.image_size
        images = {c: spaces.Box(0, 255, shape=(height, width, 3), dtype=np.uint8) for c in task.cameras}
        fields = {
            "qpos": _vector(14),
            "qvel": _vector(14),
            "env_state": _vector(self._env.physics.env_state().size),
        }
        if images:  # gymnasium allows no empty Dict space: state-only envs have no "images" key
            fields["images"] = spaces.Dict(images)
        if task.mode == "ee":
            fields.update(mocap_pose_left=_vector(7), mocap_pose_right=_vector(7), gripper_ctrl=_vector(4))
        return spaces.Dict(fields)

    def _observation(self, time_step: dm_env.TimeStep) -> dict[str, Any]:
        observation = dict(time_step.observation)
        if not observation["images"]:
            del observation["images"]
        return observation

    def _info(self) -> dict[str, Any]:
        progress = self._env.task.progress
        return {
            "stage": progress.stage,
            "max_stage": progress.max_stage,
            "is_success": progress.success,
            "is_strict_success": progress.strict_success,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode; a ``seed`` reseeds the task RNG that draws the object poses."""
        super().reset(seed=seed)
        if seed is not None:
            self._env.task.random.seed(seed)
        time_step = self._env.reset()
        return self._observation(time_step), self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        time_step = self._env.step(action)
        info = self._info()
        terminated = self.terminate_on_success and info["is_success"]
        truncated = time_step.last() and not terminated
        return self._observation(time_step), float(time_step.reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The ``render_camera`` image of the current state (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        return self._viewer_rig.render(self._env.physics.data.ptr)[self._viewer_rig.cameras[0]]

    def close(self) -> None:
        self._viewer_rig.close()
        self._env.task.camera_rig(self._env.physics).close()
