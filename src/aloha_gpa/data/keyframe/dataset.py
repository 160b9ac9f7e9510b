"""Keyframe training samples of RVT / PerAct: a fused point cloud at an input frame and a target keyframe.

The pairs are RVT's replay chains (``fill_replay`` / ``_add_keypoints_to_replay`` in RVT's
``rvt/utils/dataset.py``): every 10th frame that precedes a keyframe starts a chain (that frame ->
the first keyframe after it), (that keyframe -> the next one), ... up to the last keyframe. So every
input's target is its *next* keyframe, and a keyframe's pair recurs once per chain through it: the
keyframe observations, the inputs evaluation sees, dominate the samples as in RVT's buffer.
Tasks are sampled uniformly by the indexing itself (see :class:`KeyframeDataset`), so that the
trainer's seeded uniform permutation over ``range(len(dataset))`` stays the only sampler and resumes.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple, Protocol

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from aloha_gpa.data.folders import EPISODE_GLOB, episode_sort_key, split_episodes
from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.data.keyframe.episode import KeyframeEpisode, is_keyframe_file, read_keyframe_episode
from aloha_gpa.geometry import SCENE_BOUNDS


class KeyframeTimeline(Protocol):
    """What labelling reads of a demo (a :class:`KeyframeEpisode` is one): its frame count, the
    frames with images, the keyframe steps and their 9-D actions."""

    keyframe_steps: np.ndarray
    keyframe_actions: np.ndarray
    image_steps: np.ndarray

    def __len__(self) -> int: ...


class KeyframeItem(NamedTuple):
    """One sample before its frame is loaded: an episode (index into ``episodes``), an input step and
    the index of the target keyframe."""

    episode: int
    step: int
    keyframe: int


def input_steps(episode: KeyframeTimeline, every: int = 10) -> list[int]:
    """Frame 0, every keyframe step and every ``every``-th frame, where images were recorded."""
    if every < 1:
        raise ValueError(f"every: expected >= 1, got {every}")
    candidates = {0, *episode.keyframe_steps.tolist(), *range(0, len(episode), every)}
    return sorted(candidates & set(episode.image_steps.tolist()))


def keyframe_pairs(episode: KeyframeTimeline, every: int = 10) -> list[tuple[int, int]]:
    """The (input step, target keyframe index) pairs of one episode, sorted, repeats kept: RVT's
    replay chains (module docstring), one started at every ``every``-th frame before the last
    keyframe. A start frame without images (a file recorded with another ``--image-every``) gives
    no pair of its own; its chain's keyframe pairs still count."""
    if every < 1:
        raise ValueError(f"every: expected >= 1, got {every}")
    steps = episode.keyframe_steps.tolist()
    images = set(episode.image_steps.tolist())
    pairs = []
    for start in range(0, len(episode) - 1, every):
        following = [k for k, step in enumerate(steps) if step > start]
        if not following:
            break
        first = following[0]
        if start in images:
            pairs.append((start, first))
        pairs += [(steps[k], k + 1) for k in range(first, len(steps) - 1)]
    return sorted(pairs)


def grasp_keyframes(episode: KeyframeEpisode) -> list[int]:
    """Indices of the keyframes where the gripper closes (open before, closed at the keyframe).

    The gripper state before keyframe 0 is the episode's first frame's."""
    opened = episode.keyframe_actions[:, 7] > 0.5
    before = np.concatenate([[episode.gripper_open[0] > 0.5], opened[:-1]])
    return np.flatnonzero(before & ~opened).tolist()


def grasp_pairs(episode: KeyframeEpisode, every: int = 10) -> list[tuple[int, int]]:
    """The grasp detector's (input step, grasp keyframe index) pairs: every input with the first
    gripper-closing keyframe after it, or -1 where none follows (no grasp pending)."""
    steps = episode.keyframe_steps
    grasps = grasp_keyframes(episode)
    pairs = []
    for step in input_steps(episode, every):
        following = [k for k in grasps if steps[k] > step]
        pairs.append((step, following[0] if following else -1))
    return pairs


def fuse_point_cloud(
    observation: dict,
    cameras: Sequence[str],
    bounds: Sequence[float],
    max_points: int,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """The cameras' points of an observation (a recorded frame or the keyframe env's), fused.

    NaN background and points outside ``bounds`` (inclusive) are dropped, at most ``max_points``
    are kept (a subsample without replacement drawn from ``rng``), and the rest is padding:
    ``points`` (max_points, 3) float32 metres (padding 0), ``colors`` (max_points, 3) float32 in
    [0, 1], ``mask`` (max_points,) bool, real points first.
    """
    low, high = _float32_bounds(*_check_bounds(bounds))
    points = np.concatenate([observation["point_cloud"][c].reshape(-1, 3) for c in cameras], dtype=np.float32)
    colors = np.concatenate([observation["rgb"][c].reshape(-1, 3) for c in cameras])
    with np.errstate(invalid="ignore"):  # NaN background compares False: dropped
        inside = (points >= low) & (points <= high)
    keep = np.flatnonzero(inside[:, 0] & inside[:, 1] & inside[:, 2])
    if len(keep) > max_points:
        keep = keep[rng.choice(len(keep), max_points, replace=False)]
    count = len(keep)
    padded_points = np.zeros((max_points, 3), dtype=np.float32)
    padded_colors = np.zeros((max_points, 3), dtype=np.float32)
    padded_points[:count] = points[keep]
    padded_colors[:count] = colors[keep].astype(np.float32) / 255.0
    return {"points": padded_points, "colors": padded_colors, "mask": np.arange(max_points) < count}


def _float32_bounds(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The float32 box that keeps exactly the float32 points inside the float64 one: the bounds
    rounded inwards (comparing with the float64 bounds upcast every point, the slowest part of
    fusing a training item's cloud)."""
    low32, high32 = low.astype(np.float32), high.astype(np.float32)
    low32 = np.where(low32 < low, np.nextafter(low32, np.float32(np.inf)), low32)
    high32 = np.where(high32 > high, np.nextafter(high32, np.float32(-np.inf)), high32)
    return low32, high32


def _check_bounds(bounds: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    values = np.asarray(bounds, dtype=np.float64)
    if values.shape != (6,) or not np.all(values[:3] < values[3:]):
        raise ValueError(f"bounds: expected (x0, y0, z0, x1, y1, z1) with x0 < x1 etc., got {bounds}")
    return values[:3], values[3:]


class KeyframeDataset(Dataset):
    """RVT keyframe samples of several episodes and tasks, for the default DataLoader collate.

    An item is a dict of tensors: ``points`` (max_points, 3) float32 world metres and ``colors``
    (max_points, 3) float32 in [0, 1] of the chosen cameras' fused cloud at the input step (NaN and
    out-of-bounds points dropped, subsampled without replacement, zero-padded), ``mask``
    (max_points,) bool marking real points, ``proprio`` (4,) float32 ``low_dim_state`` at the input
    step, the target keyframe's ``position`` (3,) and ``quaternion`` (4,) wxyz float32,
    ``gripper_open`` and ``ignore_collisions`` () int64, ``pending`` () bool (whether a target
    follows; where none does, the target is the TCP's pose at the input step), ``task`` () int64
    index into :attr:`tasks`; and ``description``, one of the episode's descriptions (a str; a
    list after collation). The subsample and the description come from
    ``numpy.random.default_rng((seed, index))``, so an index always gives the same item.

    Indexing: with ``task_uniform`` the length is ``n_tasks * max_items_of_a_task`` and index ``i``
    is task ``i % n_tasks``, item ``(i // n_tasks) % n_items_of_that_task`` (smaller tasks repeat),
    so a uniform permutation of the indices draws every task equally often. Without it, the items
    of the tasks are concatenated in :attr:`tasks` order.

    Only metadata is kept (:class:`KeyframeEpisode`, no open files): each item opens its file for
    the one frame it reads, so DataLoader workers fork safely.

    Args:
        files: keyframe episode files (see :func:`keyframe_files`).
        cameras: cameras fused into the cloud; ``None``: those of the first file. Every file must
            have them.
        max_points: points per item after subsampling and padding.
        bounds: the workspace box ``(x0, y0, z0, x1, y1, z1)``, inclusive.
        every: a replay chain starts every this many frames (:func:`keyframe_pairs`); for
            :func:`grasp_pairs`, an input every this many frames besides frame 0 and the keyframes.
        seed: seed of the per-item subsample and description.
        task_uniform: index tasks uniformly (above) rather than by their number of items.
        pairs: an episode's (input step, target keyframe) pairs: :func:`keyframe_pairs` (the
            policies') or :func:`grasp_pairs` (the grasp detector's; target -1: none pending).
    """

    def __init__(
        self,
        files: Sequence[str | os.PathLike],
        *,
        cameras: tuple[str, ...] | None = None,
        max_points: int = 16384,
        bounds: Sequence[float] = SCENE_BOUNDS,
        every: int = 10,
        seed: int = 0,
        task_uniform: bool = True,
        pairs: Callable[[KeyframeEpisode, int], list[tuple[int, int]]] = keyframe_pairs,
    ) -> None:
        if not files:
            raise ValueError("files: expected at least one keyframe episode file")
        if max_points < 1:
            raise ValueError(f"max_points: expected >= 1, got {max_points}")
        _check_bounds(bounds)
        self.bounds = tuple(float(value) for value in bounds)
        self.max_points = max_points
        self.seed = seed
        self.task_uniform = task_uniform
        self.episodes = [read_keyframe_episode(Path(path)) for path in files]
        self.cameras = tuple(self.episodes[0].cameras if cameras is None else cameras)
        if not self.cameras:
            raise ValueError("cameras: expected at least one camera")
        for episode in self.episodes:
            if missing := [c for c in self.cameras if c not in episode.cameras]:
                raise EpisodeFormatError(
                    f"{episode.path}: cameras: expected {list(self.cameras)} recorded, missing {missing}"
                )
            if not episode.descriptions:
                raise EpisodeFormatError(f"{episode.path}: attrs['descriptions']: expected at least one")
        self.tasks = sorted({episode.task for episode in self.episodes})
        self.items: dict[str, list[KeyframeItem]] = {task: [] for task in self.tasks}
        for index, episode in enumerate(self.episodes):
            self.items[episode.task].extend(KeyframeItem(index, step, k) for step, k in pairs(episode, every))
        if empty := [task for task, items in self.items.items() if not items]:
            raise ValueError(f"files: no (input, keyframe) pairs for task(s) {empty}")
        self._offsets = np.cumsum([0] + [len(self.items[task]) for task in self.tasks])

    def __len__(self) -> int:
        if self.task_uniform:
            return len(self.tasks) * max(len(items) for items in self.items.values())
        return int(self._offsets[-1])

    def locate(self, index: int) -> tuple[int, KeyframeItem]:
        """The task index and the item behind dataset index ``index`` (see the class docstring)."""
        if not 0 <= index < len(self):
            raise IndexError(f"index: {index} out of range for {len(self)} items")
        if self.task_uniform:
            task = index % len(self.tasks)
            items = self.items[self.tasks[task]]
            return task, items[(index // len(self.tasks)) % len(items)]
        task = int(np.searchsorted(self._offsets, index, side="right")) - 1
        return task, self.items[self.tasks[task]][index - int(self._offsets[task])]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor | str]:
        task, item = self.locate(index)
        episode = self.episodes[item.episode]
        rng = np.random.default_rng((self.seed, index))
        description = episode.descriptions[int(rng.integers(len(episode.descriptions)))]
        cloud = fuse_point_cloud(episode.frame(item.step), self.cameras, self.bounds, self.max_points, rng)
        pending = item.keyframe >= 0
        action = episode.keyframe_actions[item.keyframe] if pending else _hold(episode, item.step)
        return {
            **{key: torch.from_numpy(value) for key, value in cloud.items()},
            "proprio": torch.tensor(episode.low_dim["low_dim_state"][item.step], dtype=torch.float32),
            "position": torch.tensor(action[:3], dtype=torch.float32),
            "quaternion": torch.tensor(action[3:7], dtype=torch.float32),
            "gripper_open": torch.tensor(round(float(action[7])), dtype=torch.int64),
            "ignore_collisions": torch.tensor(round(float(action[8])), dtype=torch.int64),
            "pending": torch.tensor(pending),
            "task": torch.tensor(task, dtype=torch.int64),
            "description": description,
        }


def _hold(episode: KeyframeEpisode, step: int) -> np.ndarray:
    """A stand-in target where no keyframe is pending: the TCP where it is, the gripper as it is."""
    return np.concatenate([episode.tcp_pose[step], [episode.gripper_open[step] > 0.5, 0.0]])


def split_per_task(files: Sequence[Path], val_fraction: float, seed: int) -> tuple[list[Path], list[Path]]:
    """Seeded episode split of each task's files (``split_episodes``), so every task is in both."""
    by_task: dict[str, list[Path]] = {}
    for path in files:
        by_task.setdefault(episode_task(path), []).append(path)
    train, val = [], []
    for task, paths in sorted(by_task.items()):
        if len(paths) < 2:
            raise ValueError(f"data: task {task!r} needs at least 2 episodes to split, found {len(paths)}")
        task_train, task_val = split_episodes(paths, val_fraction=val_fraction, seed=seed)
        train += task_train
        val += task_val
    return train, val


def episode_task(path: Path) -> str:
    """The task a keyframe episode file was recorded on (its ``task`` attribute)."""
    with h5py.File(path, "r") as file:
        return str(file.attrs.get("task", ""))


def keyframe_files(folders: Sequence[str | os.PathLike], tasks: Sequence[str] | None = None) -> list[Path]:
    """The keyframe episode files of task folders, or of folders holding task folders (one level
    down), in folder then index order; with ``tasks``, only the episodes of those tasks (by the
    file's ``task`` attribute)."""
    candidates: set[Path] = set()
    for folder in map(Path, folders):
        if not folder.is_dir():
            raise ValueError(f"folders: {folder} is not a folder")
        candidates.update(folder.glob(EPISODE_GLOB))
        candidates.update(folder.glob(f"*/{EPISODE_GLOB}"))
    files = sorted((p for p in candidates if is_keyframe_file(p)), key=episode_sort_key)
    if not files:
        raise ValueError(
            f"folders: no keyframe episode files ({EPISODE_GLOB}) in {[str(f) for f in folders]} "
            "or their subfolders"
        )
    if tasks is None:
        return files
    task_of = {path: episode_task(path) for path in files}
    found = sorted(set(task_of.values()))
    if missing := [task for task in tasks if task not in found]:
        raise ValueError(f"tasks: no episodes of {missing}; tasks found: {found}")
    return [path for path in files if task_of[path] in tasks]


__all__ = ["KeyframeDataset", "KeyframeItem", "keyframe_files", "keyframe_pairs"]
