"""A data folder: its episode files, in index order, and the environment they were recorded in.

``aloha-gpa generate`` writes ``manifest.json`` beside the episodes; its ``env`` field is the
recording's :class:`~aloha_gpa.envs.EnvConfig`. Folders without a manifest (or with one from
before the EnvConfig) are described from their first episode's metadata.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aloha_gpa.data import folders
from aloha_gpa.data.chunk.episode import summarize_episode
from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.envs import EnvConfig, RenderConfig


def episode_files(folder: str | os.PathLike, *, minimum: int = 1) -> list[Path]:
    """The episode files of ``folder`` in index order; a clear error when fewer than ``minimum``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise EpisodeFormatError(f"{folder}: data folder not found")
    files = sorted(folder.glob(folders.EPISODE_GLOB), key=folders.episode_sort_key)
    indices = [folders.episode_index(f) for f in files]
    if len(set(indices)) != len(indices):
        duplicate = next(i for i in indices if indices.count(i) > 1)
        raise EpisodeFormatError(f"{folder}: two files for episode {duplicate} (e.g. episode_1 and _001)")
    if len(files) < minimum:
        raise EpisodeFormatError(
            f"{folder}: expected at least {minimum} {folders.EPISODE_GLOB} file(s), found {len(files)}"
        )
    return files


@dataclass(frozen=True)
class Recording:
    """What a data folder holds: the environment it was recorded in, and how many episodes."""

    folder: Path
    env: EnvConfig
    episodes: int

    def to_dict(self) -> dict[str, Any]:
        return {"folder": str(self.folder), "env": self.env.to_dict(), "episodes": self.episodes}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Recording:
        return cls(Path(values["folder"]), EnvConfig.from_dict(values["env"]), int(values["episodes"]))


def _env_from_manifest(manifest: dict[str, Any], path: Path) -> EnvConfig:
    try:
        if "env" in manifest:
            return EnvConfig.from_dict(manifest["env"])
        # a manifest from before the EnvConfig: the same facts as loose fields
        render = RenderConfig.fast() if manifest["fast_render"] else RenderConfig(shadow_size=None)
        fields = ("task", "control_hz", "cameras", "image_size", "physics")
        return EnvConfig.from_dict({**{key: manifest[key] for key in fields}, "render": render})
    except KeyError as error:
        raise EpisodeFormatError(f"{path}: missing field {error.args[0]!r}") from None
    except (TypeError, ValueError) as error:
        raise EpisodeFormatError(f"{path}: invalid environment ({error})") from None


def read_recording(folder: str | os.PathLike, *, minimum: int = 2) -> Recording:
    """The recording of a data folder with at least ``minimum`` episodes.

    Read from ``manifest.json``, else from the first episode's metadata (its render look is then
    unknown and taken as the default); a LeRobotDataset folder's from its ``meta/info.json``.
    """
    from aloha_gpa.data.lerobot.dataset import is_lerobot_folder  # (it imports this module)

    folder = Path(folder)
    if is_lerobot_folder(folder):
        return _lerobot_recording(folder, minimum)
    files = episode_files(folder, minimum=minimum)
    path = folder / folders.MANIFEST
    if path.is_file():
        try:
            env = _env_from_manifest(json.loads(path.read_text()), path)
        except json.JSONDecodeError as error:
            raise EpisodeFormatError(f"{path}: not valid JSON ({error})") from None
    else:
        summary = summarize_episode(files[0])
        if summary.info is None:
            raise EpisodeFormatError(
                f"{files[0]}: no task metadata (an ACT file?) and no {folders.MANIFEST} in {folder}"
            )
        info = summary.info
        env = EnvConfig(info.task, control_hz=info.control_hz, cameras=summary.cameras,
                        image_size=summary.image_size, physics=info.physics)  # fmt: skip
    return Recording(folder, env, len(files))


def _lerobot_recording(folder: Path, minimum: int) -> Recording:
    """The recording of a LeRobotDataset folder (its env inferred; render look and physics default)."""
    from aloha_gpa.data.lerobot.dataset import read_lerobot_folder

    data = read_lerobot_folder(folder)
    if len(data.episodes) < minimum:
        raise EpisodeFormatError(
            f"{folder}: expected at least {minimum} episode(s), found {len(data.episodes)}"
        )
    return Recording(folder, data.env, len(data.episodes))
