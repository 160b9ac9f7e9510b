"""``EvalConfig``: what to evaluate, checked once on construction."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from aloha_gpa.envs import EnvConfig
from aloha_gpa.evaluation.results import EVAL_SEED


@dataclass(frozen=True)
class EvalConfig:
    """An evaluation run. Every field is checked on construction (``ValueError`` naming it).

    Attributes:
        env: the environment the episodes run in; its cameras (in this order) are the policy's,
            rendered at ``env.image_size`` (the recording's size, so frames are resized exactly
            as in training). Its mode must be ``joint`` and its seed is unused (see ``seed``).
        episodes: number of episodes; episode ``i`` uses seed ``seed + i``.
        seed: seed of the first episode (fixes the object poses).
        input_size: (height, width) the policy sees: rendered frames are resized to it with
            ``data.chunk.frames.prepare_frames``, as training resized the recorded ones; ``None``
            keeps the rendered size.
        num_envs: environments stepped in parallel (``AsyncVectorEnv`` workers when > 1).
        temporal_ensemble: ACT's ensembling coefficient the policy was built with (recorded only).
        show_progress: show a progress bar with the running success rate.
    """

    env: EnvConfig
    episodes: int = 50
    seed: int = EVAL_SEED
    input_size: tuple[int, int] | None = None
    num_envs: int = 1
    temporal_ensemble: float | None = None
    show_progress: bool = field(default=True, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"env: expected an EnvConfig, got {type(self.env).__name__}")
        if self.env.mode != "joint":
            raise ValueError(f"env.mode: policies act in joint mode, got {self.env.mode!r}")
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"episodes: expected an integer >= 1, got {self.episodes!r}")
        if not isinstance(self.seed, int) or not 0 <= self.seed <= 2**32 - self.episodes:
            raise ValueError(f"seed: expected an integer in 0..2**32 - episodes, got {self.seed!r}")
        if not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {self.num_envs!r}")
        if self.temporal_ensemble is not None and not self.temporal_ensemble >= 0:
            raise ValueError(
                f"temporal_ensemble: expected None or a number >= 0, got {self.temporal_ensemble}"
            )
        if not isinstance(self.show_progress, bool):
            raise ValueError(f"show_progress: expected True or False, got {self.show_progress!r}")
        if self.input_size is not None:
            size = tuple(self.input_size)
            if len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
                raise ValueError(
                    f"input_size: expected None or two positive integers, got {self.input_size!r}"
                )
            object.__setattr__(self, "input_size", size)
        object.__setattr__(self, "env", self.env.replace(seed=None))

    @classmethod
    def from_training_info(cls, info: Mapping[str, Any], **overrides: Any) -> EvalConfig:
        """A config that shows a policy what it was trained on, from ``load_policy``'s ``info``:
        the recording's environment with the policy's cameras, frames resized to the training
        size. ``overrides`` set any field, e.g. ``episodes`` or ``env`` (another rate)."""
        fields = {
            "env": info["env"].replace(cameras=tuple(info["cameras"])),
            "input_size": tuple(info["input_size"]),
        }
        return cls(**{**fields, **overrides})

    @property
    def steps(self) -> int:
        """Episode length in control steps."""
        return self.env.steps

    @property
    def seeds(self) -> list[int]:
        """The seed of every episode, in order."""
        return list(range(self.seed, self.seed + self.episodes))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (for ``eval_info.json``)."""
        return {
            "env": self.env.to_dict(),
            "episodes": self.episodes,
            "seed": self.seed,
            "input_size": list(self.input_size) if self.input_size else None,
            "num_envs": self.num_envs,
            "temporal_ensemble": self.temporal_ensemble,
        }
