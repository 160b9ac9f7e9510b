"""``EvalConfig``: what to evaluate, checked once on construction."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from aloha_gpa import envs
from aloha_gpa.constants import CONTROL_RATES, DEFAULT_IMAGE_SIZE, EPISODE_DURATION_S
from aloha_gpa.envs.rendering import check_cameras, check_image_size


@dataclass(frozen=True)
class EvalConfig:
    """An evaluation run. Every field is checked on construction (``ValueError`` naming it).

    Attributes:
        task: ``transfer_cube`` or ``insertion``.
        control_hz: 50 or 100; every episode lasts 8 s (400 or 800 steps).
        episodes: number of episodes; episode ``i`` uses seed ``seed + i``.
        seed: seed of the first episode (fixes the object poses).
        cameras: cameras given to the policy, in this order; ``()`` renders nothing.
        image_size: (height, width) of every image.
        fast_render: render without shadows and multisampling (``RenderConfig.fast()``).
        physics: physics profile (``act2023`` or ``current``).
        envs: environments stepped in parallel (``AsyncVectorEnv`` workers when > 1).
        temporal_ensemble: ACT's ensembling coefficient the policy was built with (recorded only).
        show_progress: show a progress bar with the running success rate.
    """

    task: str
    control_hz: int = 50
    episodes: int = 50
    seed: int = 1000
    cameras: tuple[str, ...] = ("top",)
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE
    fast_render: bool = False
    physics: str = "act2023"
    envs: int = 1
    temporal_ensemble: float | None = None
    show_progress: bool = True

    def __post_init__(self) -> None:
        if self.task not in envs.ALL_TASKS:
            raise ValueError(f"task: unknown task {self.task!r}; allowed: {list(envs.ALL_TASKS)}")
        if self.control_hz not in CONTROL_RATES:
            raise ValueError(f"control_hz: {self.control_hz!r}; allowed: {list(CONTROL_RATES)}")
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"episodes: expected an integer >= 1, got {self.episodes!r}")
        if not isinstance(self.seed, int) or not 0 <= self.seed <= 2**32 - self.episodes:
            raise ValueError(f"seed: expected an integer in 0..2**32 - episodes, got {self.seed!r}")
        if self.physics not in envs.PROFILES:
            raise ValueError(f"physics: unknown profile {self.physics!r}; allowed: {list(envs.PROFILES)}")
        if not isinstance(self.envs, int) or self.envs < 1:
            raise ValueError(f"envs: expected an integer >= 1, got {self.envs!r}")
        if self.temporal_ensemble is not None and not self.temporal_ensemble >= 0:
            raise ValueError(
                f"temporal_ensemble: expected None or a number >= 0, got {self.temporal_ensemble}"
            )
        for name in ("fast_render", "show_progress"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        object.__setattr__(self, "cameras", check_cameras(self.cameras))
        object.__setattr__(self, "image_size", check_image_size(self.image_size))

    @classmethod
    def from_training_info(cls, info: Mapping[str, Any], **overrides: Any) -> EvalConfig:
        """A config that renders what a policy was trained on, from ``load_policy``'s ``info``
        (``task``, ``control_hz``, ``cameras``, ``image_size``, ``fast_render``, ``physics``);
        ``overrides`` set any field, e.g. ``episodes`` or another ``control_hz``."""
        fields = {
            "task": info["task"],
            "control_hz": info["control_hz"],
            "cameras": tuple(info["cameras"]),
            "image_size": tuple(info["image_size"]),
            "fast_render": bool(info["fast_render"]),
            "physics": info["physics"],
        }
        return cls(**{**fields, **overrides})

    @property
    def steps(self) -> int:
        """Episode length in control steps."""
        return round(EPISODE_DURATION_S * self.control_hz)

    @property
    def seeds(self) -> list[int]:
        """The seed of every episode, in order."""
        return list(range(self.seed, self.seed + self.episodes))
