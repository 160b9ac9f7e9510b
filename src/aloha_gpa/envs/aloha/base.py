"""What both ALOHA tasks share: reset, action handling, observations and reward bookkeeping.

A concrete task (one file each) says only what differs: where its objects start, which contacts
make each reward stage, and what its strict success requires.
"""

from __future__ import annotations

import abc
import collections
from dataclasses import dataclass

import numpy as np
from dm_control.suite import base
from dm_env import specs

from aloha_gpa import batch as keys
from aloha_gpa.envs.aloha.constants import MAX_STAGE, STATE_SIZE, STRICT_HOLD_S
from aloha_gpa.envs.aloha.control import make_controller
from aloha_gpa.envs.aloha.physics import AlohaPhysics
from aloha_gpa.envs.config import EnvConfig
from aloha_gpa.envs.rendering import CameraRig

Contacts = set[frozenset[str]]


def pair(geom_a: str, geom_b: str) -> frozenset[str]:
    """An unordered contact pair, as :meth:`AlohaPhysics.contact_pairs` reports them."""
    return frozenset((geom_a, geom_b))


@dataclass
class EpisodeProgress:
    """Reward bookkeeping of the running episode.

    Attributes:
        stage: reward stage (0..4) of the latest step; 0 at reset.
        max_stage: the highest stage reached so far; legacy success is ``max_stage == 4``.
        strict_steps: consecutive steps (up to now) on which the strict condition held.
        strict_success: whether the strict condition has held for ``STRICT_HOLD_S`` at some point.
    """

    stage: int = 0
    max_stage: int = 0
    strict_steps: int = 0
    strict_success: bool = False

    @property
    def success(self) -> bool:
        """ACT's success rule: the episode reached the last reward stage."""
        return self.max_stage == MAX_STAGE


class AlohaTask(base.Task):
    """A bimanual ViperX task in joint-space (``mode="joint"``) or end-effector (``"ee"``) control.

    Object poses come from the task's own RNG (``self.random``), so a seed fixes the episode.
    """

    name: str = ""

    def __init__(self, config: EnvConfig, *, random: int | np.random.RandomState | None = None) -> None:
        super().__init__(random=random)
        self.config = config
        self.controller = make_controller(config.mode, config.control_hz)
        self.strict_hold_steps = round(STRICT_HOLD_S * config.control_hz)
        self.progress = EpisodeProgress()
        self.initial_env_state: np.ndarray | None = None  # the objects' qpos at the last reset
        self._rig: CameraRig | None = None
        self.render_images = True
        """Whether observations render the cameras; when False they repeat the last rendered
        frames (for a caller that will not look at them, e.g. a policy between chunks)."""
        self._frames: dict[str, np.ndarray] | None = None

    # --- what each task defines -------------------------------------------------------------
    @abc.abstractmethod
    def sample_env_state(self) -> np.ndarray:
        """Initial qpos of the task's free objects, drawn from ``self.random``."""

    @abc.abstractmethod
    def stage(self, contacts: Contacts) -> int:
        """Reward stage 0..4 of a set of contact pairs."""

    @abc.abstractmethod
    def strict_condition(self, contacts: Contacts) -> bool:
        """Whether this step satisfies the task's strict-success condition."""

    @property
    def mode(self) -> str:
        return self.config.mode

    @property
    def control_hz(self) -> int:
        return self.config.control_hz

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.config.cameras

    @property
    def image_size(self) -> tuple[int, int]:
        return self.config.image_size

    # --- dm_control Task interface ----------------------------------------------------------
    def initialize_episode(self, physics: AlohaPhysics) -> None:
        """Robot to its start pose, objects to freshly drawn poses, progress cleared."""
        self.controller.reset(physics)
        self.initial_env_state = self.sample_env_state()
        physics.set_env_state(self.initial_env_state)
        self.progress = EpisodeProgress()
        super().initialize_episode(physics)

    def action_spec(self, physics: AlohaPhysics) -> specs.BoundedArray:
        low, high = self.controller.bounds(physics)
        return specs.BoundedArray(low.shape, np.float64, low, high, name="action")

    def before_step(self, action: np.ndarray, physics: AlohaPhysics) -> None:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.controller.action_size,):
            raise ValueError(
                f"action: expected shape ({self.controller.action_size},) in {self.mode} mode, "
                f"got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action: expected finite values, got {action}")
        self.controller.apply(action, physics)

    def after_step(self, physics: AlohaPhysics) -> None:
        contacts = physics.contact_pairs()
        progress = self.progress
        progress.stage = self.stage(contacts)
        progress.max_stage = max(progress.max_stage, progress.stage)
        progress.strict_steps = progress.strict_steps + 1 if self.strict_condition(contacts) else 0
        if progress.strict_steps >= self.strict_hold_steps:
            progress.strict_success = True

    def get_reward(self, physics: AlohaPhysics) -> float:
        return float(self.progress.stage)

    def observation_spec(self, physics: AlohaPhysics) -> collections.OrderedDict:
        """Specs of :meth:`get_observation`, without rendering (images as uint8 arrays)."""
        vector = {keys.QPOS: STATE_SIZE, keys.QVEL: STATE_SIZE, keys.ENV_STATE: physics.env_state().size}
        spec = collections.OrderedDict(
            (name, specs.Array((size,), np.float64, name=name)) for name, size in vector.items()
        )
        image_shape = (*self.image_size, 3)
        spec[keys.IMAGES] = {c: specs.Array(image_shape, np.uint8, name=c) for c in self.cameras}
        spec.update(
            (name, specs.Array((size,), np.float64, name=name))
            for name, size in self.controller.observation_sizes.items()
        )
        return spec

    def get_observation(self, physics: AlohaPhysics) -> collections.OrderedDict:
        observation = collections.OrderedDict()
        observation[keys.QPOS] = physics.qpos()
        observation[keys.QVEL] = physics.qvel()
        observation[keys.ENV_STATE] = physics.env_state()
        if self.render_images or self._frames is None:
            self._frames = self.camera_rig(physics).render(physics.data.ptr)
        observation[keys.IMAGES] = self._frames
        observation.update(self.controller.observe(physics))
        return observation

    def camera_rig(self, physics: AlohaPhysics) -> CameraRig:
        """The rig that renders this task's cameras (created once)."""
        if self._rig is None:
            self._rig = CameraRig(physics.model.ptr, self.cameras, self.image_size, self.config.render)
        return self._rig

    def close(self) -> None:
        """Release the cameras' GL context."""
        if self._rig is not None:
            self._rig.close()
