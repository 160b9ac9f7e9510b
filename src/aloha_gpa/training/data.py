"""What a training run reads: the episode files of a data folder, what they were recorded with,
and a batch order that a resumed (or distributed) run reproduces exactly."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Sampler

from aloha_gpa.data.episode import EpisodeFormatError, read_episode, summarize_episode

RECORDING_FIELDS = ("task", "control_hz", "cameras", "image_size", "physics", "fast_render")


def episode_files(folder: str | os.PathLike) -> list[Path]:
    """The ``episode_*.hdf5`` files of a data folder, sorted; a clear error when there are none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise EpisodeFormatError(f"{folder}: data folder not found")
    files = sorted(folder.glob("episode_*.hdf5"))
    if len(files) < 2:
        raise EpisodeFormatError(
            f"{folder}: expected at least 2 episode_*.hdf5 files (one to train, one to validate), "
            f"found {len(files)}"
        )
    return files


def recording_info(folder: str | os.PathLike) -> dict[str, Any]:
    """Task, rate, cameras, image size, physics and render quality of a data folder.

    Read from ``manifest.json`` (written by ``aloha-gpa generate``), else from the first episode's
    metadata (render quality then unknown: assumed default).
    """
    folder = Path(folder)
    files = episode_files(folder)
    manifest_path = folder / "manifest.json"
    if manifest_path.is_file():
        try:
            manifest = json.loads(manifest_path.read_text())
        except json.JSONDecodeError as error:
            raise EpisodeFormatError(f"{manifest_path}: not valid JSON ({error})") from None
        missing = [key for key in RECORDING_FIELDS if key not in manifest]
        if missing:
            raise EpisodeFormatError(f"{manifest_path}: missing field {missing[0]!r}")
        info = {key: manifest[key] for key in RECORDING_FIELDS}
    else:
        episode = read_episode(files[0], cameras=())
        summary = summarize_episode(files[0])
        if episode.info is None:
            raise EpisodeFormatError(
                f"{files[0]}: no task metadata (an ACT file?) and no manifest.json in {folder}"
            )
        info = {
            "task": episode.info.task,
            "control_hz": episode.info.control_hz,
            "cameras": list(summary.cameras),
            "image_size": list(summary.image_size or ()),
            "physics": episode.info.physics,
            "fast_render": False,
        }
    info["cameras"], info["image_size"] = list(info["cameras"]), list(info["image_size"])
    return {**info, "folder": str(folder), "episodes": len(files)}


class StepBatchSampler(Sampler[list[int]]):
    """Endless batches in a seeded order that depends only on the step.

    Epoch e is a permutation drawn from ``seed + e``; each process takes every ``world_size``-th
    item of it (from ``rank``) and cuts that into batches (the last partial one dropped). Batch s
    is therefore a function of (seed, s, rank, world_size), so a run resumed at step s sees the
    same batches as one that never stopped.
    """

    def __init__(
        self,
        n_items: int,
        batch_size: int,
        *,
        seed: int,
        start_step: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        self.per_epoch = (n_items // world_size) // batch_size
        if self.per_epoch < 1:
            raise ValueError(
                f"batch_size: {batch_size} x {world_size} processes exceeds the {n_items} training items"
            )
        self.n_items, self.batch_size, self.seed = n_items, batch_size, seed
        self.start_step, self.rank, self.world_size = start_step, rank, world_size

    def _epoch(self, epoch: int) -> list[list[int]]:
        generator = torch.Generator().manual_seed(self.seed + epoch)
        order = torch.randperm(self.n_items, generator=generator)[self.rank :: self.world_size].tolist()
        return [order[i * self.batch_size : (i + 1) * self.batch_size] for i in range(self.per_epoch)]

    def __iter__(self) -> Iterator[list[int]]:
        epoch, offset = divmod(self.start_step, self.per_epoch)
        while True:
            yield from self._epoch(epoch)[offset:]
            epoch, offset = epoch + 1, 0
