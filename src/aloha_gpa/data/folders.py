"""Data folders of either family: episode file names and order, the manifest, seeded episode splits.

File names are ACT's: ``episode_0.hdf5``, ``episode_1.hdf5``, ... (ACT's ``load_data`` opens
``episode_{i}.hdf5`` for i in 0..n-1). Folders written before this naming
(``episode_000.hdf5``) read too: :func:`episode_index` parses both.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

COMPRESSIONS = ("none", "lzf", "gzip")
"""Image compression choices (h5py filters; lzf and gzip need no plugin to read)."""


EPISODE_GLOB = "episode_*.hdf5"
"""Episode files of a folder (ACT's names and our earlier zero-padded ones)."""


_EPISODE_NAME = re.compile(r"episode_(\d+)\.hdf5")


def episode_filename(index: int) -> str:
    """ACT's name of episode ``index``: ``episode_{index}.hdf5``."""
    return f"episode_{index}.hdf5"


def episode_index(path: str | os.PathLike) -> int:
    """The index in an episode file's name (``episode_7.hdf5`` or ``episode_007.hdf5`` -> 7)."""
    match = _EPISODE_NAME.fullmatch(Path(path).name)
    if match is None:
        raise ValueError(f"{path}: not an episode file name (expected episode_<index>.hdf5)")
    return int(match.group(1))


def episode_sort_key(path: str | os.PathLike) -> tuple[str, int, str]:
    """Sorts episode files by folder, then index (``episode_2`` before ``episode_10``), then name."""
    path = Path(path)
    match = _EPISODE_NAME.fullmatch(path.name)
    return str(path.parent), int(match.group(1)) if match else -1, path.name


MANIFEST = "manifest.json"
"""The file ``aloha-gpa generate`` writes beside the episodes."""


def split_episodes(
    paths: Sequence[str | os.PathLike], *, val_fraction: float = 0.2, seed: int = 0
) -> tuple[list[Path], list[Path]]:
    """Seeded episode-level split into (train, val); both non-empty when there are >= 2 episodes."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction: expected a value in [0, 1), got {val_fraction}")
    paths = sorted((Path(p) for p in paths), key=episode_sort_key)
    if not paths:
        raise ValueError("paths: expected at least one episode file")
    train, val = split_indices(len(paths), val_fraction=val_fraction, seed=seed)
    return [paths[i] for i in train], [paths[i] for i in val]


def split_indices(n: int, *, val_fraction: float = 0.2, seed: int = 0) -> tuple[list[int], list[int]]:
    """:func:`split_episodes` on episode positions ``0 .. n-1`` (a LeRobotDataset's episodes)."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction: expected a value in [0, 1), got {val_fraction}")
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(max(round(val_fraction * n), int(val_fraction > 0)), n - 1)
    return sorted(int(i) for i in order[n_val:]), sorted(int(i) for i in order[:n_val])  # index order
