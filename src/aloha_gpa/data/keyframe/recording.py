"""What a multi-task keyframe training set holds: its folders, tasks, episodes and environment.

The keyframe counterpart of :class:`~aloha_gpa.data.chunk.recordings.Recording`, saved in a run's and a
checkpoint's ``config.json`` so an evaluation rebuilds the environments the demos came from.
Every task must have been recorded with the same cameras, image size and look (the policy fuses
the same cameras at test time).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.data.keyframe.dataset import keyframe_files
from aloha_gpa.data.keyframe.episode import read_keyframe_episode
from aloha_gpa.envs import EnvConfig


@dataclass(frozen=True)
class KeyframeRecording:
    """Task folders, the tasks and episode counts they hold, and the shared environment settings.

    ``env`` is the first task's :class:`EnvConfig`; :meth:`env_for` gives any task's.
    """

    folders: tuple[str, ...]
    tasks: tuple[str, ...]
    episodes: dict[str, int]
    env: EnvConfig

    def env_for(self, task: str) -> EnvConfig:
        if task not in self.tasks:
            raise ValueError(f"task: {task!r} is not among the trained tasks {list(self.tasks)}")
        return self.env.replace(task=task, variation=None, seed=None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "folders": list(self.folders),
            "tasks": list(self.tasks),
            "episodes": dict(self.episodes),
            "env": self.env.to_dict(),
        }

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> KeyframeRecording:
        return cls(
            tuple(values["folders"]),
            tuple(values["tasks"]),
            {task: int(n) for task, n in values["episodes"].items()},
            EnvConfig.from_dict(values["env"]),
        )


def _look(env: EnvConfig) -> tuple:
    return env.cameras, env.image_size, env.render


def read_keyframe_recording(
    folders: Sequence[str | os.PathLike], tasks: Sequence[str] | None = None
) -> KeyframeRecording:
    """The recording of ``folders`` (task folders or their parents), restricted to ``tasks``."""
    files = keyframe_files([Path(folder) for folder in folders], tasks)
    counts: Counter[str] = Counter()
    first: EnvConfig | None = None
    for path in files:
        episode = read_keyframe_episode(path)
        counts[episode.task] += 1
        env = EnvConfig.from_dict(episode.env)
        first = first or env
        if _look(env) != _look(first):
            raise EpisodeFormatError(
                f"{path}: recorded with cameras {env.cameras} at {env.image_size} ({env.render}), "
                f"unlike {files[0]}; train on episodes of one camera set, size and look"
            )
    names = tuple(sorted(counts))
    return KeyframeRecording(
        tuple(str(folder) for folder in folders),
        names,
        dict(sorted(counts.items())),
        first.replace(task=names[0], variation=None, seed=None),
    )
