"""Camera frames of a set of episodes, held in memory or read lazily from the files.

Small sets are loaded (and resized) once; large ones keep only an index and read each frame when
asked, with one h5py handle per process, so DataLoader workers never share a handle.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np
import torch
from torchvision.transforms.v2 import functional as F

from aloha_gpa.data.chunk import schema
from aloha_gpa.data.chunk.episode import summarize_episode
from aloha_gpa.data.hdf5 import EpisodeFormatError

DEFAULT_MEMORY_BUDGET = 4 * 1024**3
"""Image bytes up to which a set is loaded into memory (4 GiB)."""


def prepare_frames(frames: np.ndarray, size: tuple[int, int] | None) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, h, w) uint8, resized (bilinear, antialiased) when asked.

    Every frame a policy sees goes through this: training frames from the files, and the
    evaluation frames rendered at the recorded size (``evaluation.chunk.rollout.policy_observation``).
    """
    tensor = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2)
    if size is not None and tuple(tensor.shape[-2:]) != tuple(size):
        tensor = F.resize(tensor, list(size), antialias=True)
    return tensor.contiguous()


class FrameStore:
    """Frames ``(episode, t) -> (n_cameras, 3, h, w) uint8`` for a list of episode files.

    Args:
        paths: episode files.
        cameras: cameras to serve, in this order.
        input_size: (h, w) to resize to; ``None`` keeps the recorded size.
        in_memory: force a strategy; ``None`` loads into memory when the (resized) frames fit
            ``memory_budget`` bytes.
    """

    def __init__(
        self,
        paths: Sequence[str | os.PathLike],
        cameras: Sequence[str],
        *,
        input_size: tuple[int, int] | None = None,
        in_memory: bool | None = None,
        memory_budget: int = DEFAULT_MEMORY_BUDGET,
    ) -> None:
        self.paths = [Path(p) for p in paths]
        self.cameras = tuple(cameras)
        summaries = [summarize_episode(p) for p in self.paths]
        for summary in summaries:
            missing = [c for c in self.cameras if c not in summary.cameras]
            if missing:
                raise EpisodeFormatError(
                    f"{summary.path}: {schema.IMAGES}/{missing[0]}: expected camera {missing[0]!r}, "
                    f"found only {list(summary.cameras)}"
                )
        sizes = {s.image_size for s in summaries}
        if input_size is None and len(sizes) > 1:
            raise ValueError(f"input_size: episodes have different image sizes {sorted(sizes)}; pass one")
        self.input_size = tuple(input_size) if input_size is not None else next(iter(sizes))
        self.lengths = [s.length for s in summaries]
        frame_bytes = len(self.cameras) * 3 * self.input_size[0] * self.input_size[1]
        self.total_bytes = frame_bytes * sum(self.lengths)
        fits = self.total_bytes <= memory_budget
        self.strategy = "memory" if (in_memory if in_memory is not None else fits) else "lazy"
        self._frames: list[torch.Tensor] = []
        self._handles: dict[Path, h5py.File] = {}
        self._handles_pid = os.getpid()
        if self.strategy == "memory":
            self._frames = [self._load_episode(p) for p in self.paths]

    @property
    def memory_bytes(self) -> int:
        """Bytes of frames held in memory (0 when reading lazily)."""
        return sum(f.numel() for f in self._frames)

    def describe(self) -> str:
        """One line: strategy and memory, for logs."""
        size = "x".join(map(str, self.input_size))
        if self.strategy == "memory":
            where = f"in memory ({self.memory_bytes / 1e6:.0f} MB)"
        else:
            where = f"read lazily from disk (would take {self.total_bytes / 1e6:.0f} MB in memory)"
        return f"{len(self.paths)} episodes, {sum(self.lengths)} frames of {self.cameras} at {size}, {where}"

    def _load_episode(self, path: Path) -> torch.Tensor:
        with h5py.File(path, "r") as file:
            per_camera = [
                prepare_frames(file[f"{schema.IMAGES}/{c}"][()], self.input_size) for c in self.cameras
            ]
        return torch.stack(per_camera, dim=1)  # (T, n_cameras, 3, h, w)

    def _handle(self, path: Path) -> h5py.File:
        if self._handles_pid != os.getpid():  # a forked DataLoader worker: open its own handles
            self._handles, self._handles_pid = {}, os.getpid()
        if path not in self._handles:
            self._handles[path] = h5py.File(path, "r")
        return self._handles[path]

    def frame(self, episode: int, t: int) -> torch.Tensor:
        """Frame ``t`` of episode ``episode``: (n_cameras, 3, h, w) uint8."""
        if self.strategy == "memory":
            return self._frames[episode][t]
        file = self._handle(self.paths[episode])
        images = [file[f"{schema.IMAGES}/{c}"][t : t + 1] for c in self.cameras]
        return torch.cat([prepare_frames(image, self.input_size) for image in images])

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_handles"] = {}  # h5py handles cannot be pickled; workers reopen them
        return state


class MemoryFrames:
    """Frames already decoded into memory, served as :class:`FrameStore` serves them (a
    LeRobotDataset's frames, decoded from its videos).

    Args:
        episodes: per episode, (T, n_cameras, 3, h, w) uint8.
        cameras: the cameras of axis 1, in order.
        source: where the frames came from, for ``describe()``.
    """

    strategy = "memory"

    def __init__(self, episodes: Sequence[torch.Tensor], cameras: Sequence[str], source: str) -> None:
        self._frames = list(episodes)
        self.cameras = tuple(cameras)
        self.source = source
        self.lengths = [len(frames) for frames in self._frames]
        self.input_size = tuple(self._frames[0].shape[-2:]) if self._frames else (0, 0)

    @property
    def memory_bytes(self) -> int:
        return sum(f.numel() for f in self._frames)

    def describe(self) -> str:
        size = "x".join(map(str, self.input_size))
        return (
            f"{len(self._frames)} episodes, {sum(self.lengths)} frames of {self.cameras} at {size}, "
            f"decoded from {self.source} into memory ({self.memory_bytes / 1e6:.0f} MB)"
        )

    def frame(self, episode: int, t: int) -> torch.Tensor:
        """Frame ``t`` of episode ``episode``: (n_cameras, 3, h, w) uint8."""
        return self._frames[episode][t]
