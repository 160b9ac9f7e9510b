"""Normalisation statistics of a set of episodes (they feed ``models.Normalizer``)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from aloha_gpa.data.chunk.episode import read_episode

MIN_STD = 1e-2
"""Standard deviations are clipped from below, so near-constant joints are not blown up."""


def normalization_stats(paths: Sequence[str | os.PathLike]) -> dict[str, np.ndarray]:
    """Mean and std (clipped at :data:`MIN_STD`) of qpos and action over every step of ``paths``.

    Returns ``qpos_mean``, ``qpos_std``, ``action_mean``, ``action_std`` (float64 arrays), the
    arguments of ``models.Normalizer``.
    """
    if not paths:
        raise ValueError("paths: expected at least one training episode")
    episodes = [read_episode(p, cameras=()) for p in paths]
    return normalization_stats_from_arrays([e.qpos for e in episodes], [e.action for e in episodes])


def normalization_stats_from_arrays(
    qpos: Sequence[np.ndarray], actions: Sequence[np.ndarray]
) -> dict[str, np.ndarray]:
    """:func:`normalization_stats` of episodes given as arrays (a LeRobotDataset's)."""
    if not qpos:
        raise ValueError("qpos: expected at least one training episode")
    stats = {}
    for name, arrays in (("qpos", qpos), ("action", actions)):
        values = np.concatenate(list(arrays)).astype(np.float64)
        stats[f"{name}_mean"] = values.mean(0)
        stats[f"{name}_std"] = np.maximum(values.std(0), MIN_STD)
    return stats
