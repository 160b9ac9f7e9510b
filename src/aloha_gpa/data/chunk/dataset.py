"""torch datasets for policy training (action chunks) and for grasp-detector pretraining."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from aloha_gpa import batch
from aloha_gpa.data.chunk.episode import read_episode
from aloha_gpa.data.chunk.frames import DEFAULT_MEMORY_BUDGET, FrameStore, MemoryFrames
from aloha_gpa.data.chunk.grasps import GripperKinematics, grasp_events
from aloha_gpa.envs.aloha.constants import ARMS
from aloha_gpa.geometry import POSE_SIZE


class DemoDataset(Dataset):
    """Every step of every episode as a training item for chunk policies.

    An item is a dict: ``images`` (n_cameras, 3, h, w) uint8 (kept uint8 until the model),
    ``qpos`` (14,) float32 at step t, ``action`` (chunk_size, 14) float32 for steps
    t .. t+chunk_size-1, zero beyond the episode's end, ``is_pad`` (chunk_size,) bool marking
    those padded entries, and ``episode`` / ``t`` indices.

    Args:
        paths: episode files.
        chunk_size: actions per item (ACT's k).
        cameras: cameras per item, in this order.
        input_size: (h, w) to resize frames to; ``None`` keeps the recorded size.
        in_memory: force the frame strategy; ``None`` decides by ``memory_budget`` (see ``describe()``).
    """

    def __init__(
        self,
        paths: Sequence[str | os.PathLike],
        *,
        chunk_size: int,
        cameras: Sequence[str] = ("top",),
        input_size: tuple[int, int] | None = None,
        in_memory: bool | None = None,
        memory_budget: int = DEFAULT_MEMORY_BUDGET,
    ) -> None:
        frames = FrameStore(
            paths, cameras, input_size=input_size, in_memory=in_memory, memory_budget=memory_budget
        )
        episodes = [read_episode(p, cameras=()) for p in frames.paths]
        self._set(frames, [e.qpos for e in episodes], [e.action for e in episodes], chunk_size)

    @classmethod
    def from_arrays(
        cls,
        frames: MemoryFrames,
        qpos: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        *,
        chunk_size: int,
    ) -> DemoDataset:
        """The same items from episodes already in memory (a LeRobotDataset's), not from files."""
        dataset = cls.__new__(cls)
        dataset._set(frames, qpos, actions, chunk_size)
        return dataset

    def _set(
        self,
        frames: FrameStore | MemoryFrames,
        qpos: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        chunk_size: int,
    ) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size: expected >= 1, got {chunk_size}")
        self.chunk_size = chunk_size
        self.frames = frames
        self.qpos = [torch.from_numpy(np.asarray(q, np.float32)) for q in qpos]
        self.actions = [torch.from_numpy(np.asarray(a, np.float32)) for a in actions]
        self.index = [(e, t) for e, length in enumerate(self.frames.lengths) for t in range(length)]

    def describe(self) -> str:
        """How the frames are held and how much memory they take."""
        return self.frames.describe()

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        episode, t = self.index[item]
        actions = self.actions[episode][t : t + self.chunk_size]
        valid = len(actions)
        chunk = torch.zeros(self.chunk_size, actions.shape[1])
        chunk[:valid] = actions
        is_pad = torch.arange(self.chunk_size) >= valid
        return {
            batch.IMAGES: self.frames.frame(episode, t),
            batch.QPOS: self.qpos[episode][t],
            batch.ACTION: chunk,
            batch.IS_PAD: is_pad,
            batch.EPISODE: torch.tensor(episode),
            batch.STEP: torch.tensor(t),
        }


class GraspDataset(Dataset):
    """Frames before each arm's grasp, labelled with the gripper pose at that grasp.

    For frame t, arm a's label is the gripper pose (position + 6-D rotation) at a's first grasp
    event at or after t, with ``valid[a]`` true; when a has no later grasp the label is zero and
    ``valid[a]`` false. Frames after every arm's last grasp carry no label and are left out.
    Items: ``images`` (n_cameras, 3, h, w) uint8, ``pose`` (2, 9) float32 (left, right),
    ``valid`` (2,) bool.
    """

    def __init__(
        self,
        paths: Sequence[str | os.PathLike],
        *,
        cameras: Sequence[str] = ("top",),
        input_size: tuple[int, int] | None = None,
        in_memory: bool | None = None,
        memory_budget: int = DEFAULT_MEMORY_BUDGET,
    ) -> None:
        self.frames = FrameStore(
            paths, cameras, input_size=input_size, in_memory=in_memory, memory_budget=memory_budget
        )
        self.n_arms = len(ARMS)
        kinematics = GripperKinematics()
        self.items: list[tuple[int, int, torch.Tensor, torch.Tensor]] = []
        for episode_index, path in enumerate(self.frames.paths):
            episode = read_episode(path, cameras=())
            events = episode.info.grasp_steps if episode.info is not None else grasp_events(episode.action)
            poses = kinematics.event_poses(episode.qpos, events)
            self.items.extend(self._label_frames(episode_index, len(episode), events, poses))

    @staticmethod
    def _label_frames(
        episode: int, length: int, events: dict[str, np.ndarray], poses: dict[str, np.ndarray]
    ) -> Iterator[tuple[int, int, torch.Tensor, torch.Tensor]]:
        """(episode, t, pose (2, 9), valid (2,)) for every frame up to the last grasp."""
        last = max((int(steps[-1]) for steps in events.values() if len(steps)), default=-1)
        for t in range(min(last + 1, length)):
            pose = torch.zeros(len(ARMS), POSE_SIZE)
            valid = torch.zeros(len(ARMS), dtype=torch.bool)
            for a, arm in enumerate(ARMS):
                later = np.flatnonzero(events[arm] >= t)
                if len(later):
                    pose[a] = torch.from_numpy(poses[arm][later[0]].astype(np.float32))
                    valid[a] = True
            yield episode, t, pose, valid

    def describe(self) -> str:
        """How many labelled frames, and how the frames are held."""
        return f"{len(self.items)} labelled frames; {self.frames.describe()}"

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        episode, t, pose, valid = self.items[item]
        return {batch.IMAGES: self.frames.frame(episode, t), batch.POSE: pose, batch.VALID: valid}
