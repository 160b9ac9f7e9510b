"""gymnasium adapter over any suite's dm_control environment.

Spaces come from the environment's dm_env specs (uint8 arrays -> [0, 255] boxes, bounded arrays
-> their bounds, other arrays -> unbounded float boxes); ``info`` from the task's ``progress``.
``obs_type`` gives ALOHA tasks gym-aloha's observation layouts instead, so code written for
gym-aloha (LeRobot's ``lerobot-eval`` among it) runs on these environments unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import dm_env
import gymnasium
import numpy as np
from dm_control.rl import control
from dm_env import specs
from gymnasium import spaces

from aloha_gpa import batch as keys
from aloha_gpa.envs.config import EnvConfig
from aloha_gpa.envs.rendering import CameraRig

OBS_TYPES = ("pixels", "pixels_agent_pos")
"""gym-aloha's observation layouts: ``pixels`` is ``{camera: HxWx3 uint8}``, ``pixels_agent_pos``
is ``{"pixels": {camera: ...}, "agent_pos": qpos}``."""
AGENT_POS_BOUND = 1000.0
"""gym-aloha's bound of its ``agent_pos`` box."""


def space_from_spec(spec: Any) -> spaces.Space | None:
    """The gymnasium space of a (nested) dm_env spec; ``None`` for an empty dict."""
    if isinstance(spec, Mapping):
        fields = {key: space_from_spec(value) for key, value in spec.items()}
        fields = {key: value for key, value in fields.items() if value is not None}
        return spaces.Dict(fields) if fields else None  # gymnasium allows no empty Dict
    if spec.dtype == np.uint8:
        return spaces.Box(0, 255, shape=spec.shape, dtype=np.uint8)
    if isinstance(spec, specs.BoundedArray):
        low = np.broadcast_to(spec.minimum, spec.shape)
        high = np.broadcast_to(spec.maximum, spec.shape)
        return spaces.Box(low, high, dtype=np.float64)
    return spaces.Box(-np.inf, np.inf, shape=spec.shape, dtype=np.float64)


def _checked_obs_type(obs_type: str | None, config: EnvConfig) -> str | None:
    """``obs_type`` if the task can show it (one-line errors otherwise)."""
    if obs_type is None:
        return None
    if obs_type not in OBS_TYPES:
        raise ValueError(f"obs_type: {obs_type!r}; allowed: {[None, *OBS_TYPES]}")
    if config.suite.name != "aloha" or not config.cameras:
        raise ValueError(
            f"obs_type: gym-aloha's layouts need an ALOHA task with cameras; got {config.task!r} "
            f"with cameras {list(config.cameras)}"
        )
    return obs_type


class SuiteGymEnv(gymnasium.Env):
    """One task of any suite behind gymnasium's API.

    Built from an :class:`EnvConfig` (``config=``), or from a task name and its settings as
    ``gymnasium.make`` passes them. Observations are the dm_control observation dict; with
    ``cameras=()`` the ``images`` key is left out. The reward is the current stage.
    ``terminated`` becomes true when the episode first reaches its last stage (unless
    ``terminate_on_success=False``); ``truncated`` at the time limit. ``info`` holds ``stage``,
    ``max_stage``, ``is_success`` and ``is_strict_success``. ``render_mode="rgb_array"`` renders
    ``render_camera`` (default: the first camera, else the suite's default camera).
    ``obs_type`` (ALOHA tasks, with cameras): one of :data:`OBS_TYPES`, gym-aloha's layouts of the
    same images and joint positions; ``None`` keeps the dm_control dict.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str | None = None,
        *,
        config: EnvConfig | None = None,
        terminate_on_success: bool = True,
        render_mode: str | None = None,
        render_camera: str | None = None,
        obs_type: str | None = None,
        **settings: Any,
    ) -> None:
        if (config is None) == (task is None) or (config is not None and settings):
            raise ValueError("SuiteGymEnv: pass either config=EnvConfig(...) or a task with its settings")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r}; allowed: [None, 'rgb_array']")
        self.config = config if config is not None else EnvConfig(task, **settings)
        self.obs_type = _checked_obs_type(obs_type, self.config)
        self._env = self.config.suite.build(self.config)
        self.task_name = self.config.task
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.config.control_hz}
        camera = render_camera or (self.config.cameras or self.config.suite.default_cameras)[0]
        if camera not in self.config.suite.cameras:
            raise ValueError(
                f"render_camera: unknown camera {camera!r}; allowed: {list(self.config.suite.cameras)}"
            )
        self._viewer_rig = CameraRig(
            self._env.physics.model.ptr, (camera,), self.config.image_size, self.config.render
        )
        self.action_space = space_from_spec(self._env.action_spec())
        self.observation_space = self._observation_space()

    def _observation_space(self) -> spaces.Space:
        """The dm_control spec's space, or the ``obs_type`` layout's."""
        dm_space = space_from_spec(self._env.observation_spec())
        if self.obs_type is None:
            return dm_space
        pixels = dm_space[keys.IMAGES]
        if self.obs_type == "pixels":
            return pixels
        shape = dm_space[keys.QPOS].shape
        agent_pos = spaces.Box(-AGENT_POS_BOUND, AGENT_POS_BOUND, shape=shape, dtype=np.float64)
        return spaces.Dict({"pixels": pixels, "agent_pos": agent_pos})

    @property
    def render_images(self) -> bool:
        """Whether steps render the cameras (ALOHA tasks). Set it to False only while nobody looks
        at the frames: observations then repeat the last rendered ones, at no rendering cost."""
        return getattr(self._env.task, "render_images", True)

    @render_images.setter
    def render_images(self, value: bool) -> None:
        if not hasattr(self._env.task, "render_images"):
            raise AttributeError(f"render_images: the {self.task_name} task always renders")
        self._env.task.render_images = bool(value)

    @property
    def dm_control_env(self) -> control.Environment:
        """The wrapped dm_control ``Environment``."""
        return self._env

    def _observation(self, time_step: dm_env.TimeStep) -> dict[str, Any]:
        observation = dict(time_step.observation)
        if self.obs_type == "pixels":
            return dict(observation[keys.IMAGES])
        if self.obs_type == "pixels_agent_pos":
            return {"pixels": dict(observation[keys.IMAGES]), "agent_pos": observation[keys.QPOS]}
        if not observation.get(keys.IMAGES, True):
            del observation[keys.IMAGES]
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
        self._env.task.close()
