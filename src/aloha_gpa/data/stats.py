"""Normalisation statistics that live inside the policy (saved in its state_dict)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from aloha_gpa.data import schema
from aloha_gpa.data.episode import read_episode

MIN_STD = 1e-2
"""Standard deviations are clipped from below, so near-constant joints are not blown up."""


class Normalizer(nn.Module):
    """Mean/std of qpos and action over the training episodes, as buffers.

    ``normalize_*`` maps raw values to zero mean and unit variance, ``unnormalize_action`` back.
    An empty instance (``Normalizer()``) can receive a saved ``state_dict``.
    """

    def __init__(
        self,
        qpos_mean: torch.Tensor | None = None,
        qpos_std: torch.Tensor | None = None,
        action_mean: torch.Tensor | None = None,
        action_std: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        size = schema.STATE_SIZE
        values = {
            "qpos_mean": qpos_mean if qpos_mean is not None else torch.zeros(size),
            "qpos_std": qpos_std if qpos_std is not None else torch.ones(size),
            "action_mean": action_mean if action_mean is not None else torch.zeros(size),
            "action_std": action_std if action_std is not None else torch.ones(size),
        }
        for name, value in values.items():
            self.register_buffer(name, torch.as_tensor(value, dtype=torch.float32).clone())

    @classmethod
    def from_episodes(cls, paths: Sequence[str | os.PathLike]) -> Normalizer:
        """Statistics over every step of the given (training) episodes."""
        if not paths:
            raise ValueError("paths: expected at least one training episode")
        episodes = [read_episode(p, cameras=()) for p in paths]
        qpos = np.concatenate([e.qpos for e in episodes]).astype(np.float64)
        action = np.concatenate([e.action for e in episodes]).astype(np.float64)

        def stats(x: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
            return torch.from_numpy(x.mean(0)), torch.from_numpy(np.maximum(x.std(0), MIN_STD))

        return cls(*stats(qpos), *stats(action))

    def normalize_qpos(self, qpos: torch.Tensor) -> torch.Tensor:
        return (qpos - self.qpos_mean) / self.qpos_std

    def normalize_action(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_mean) / self.action_std

    def unnormalize_action(self, action: torch.Tensor) -> torch.Tensor:
        return action * self.action_std + self.action_mean
