"""The normaliser that lives inside a policy (its statistics are saved in the policy's state_dict)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn

FIELDS = ("qpos_mean", "qpos_std", "action_mean", "action_std")


class Normalizer(nn.Module):
    """Mean/std of qpos and action over the training episodes, as buffers.

    ``normalize_*`` maps raw values to zero mean and unit variance, ``unnormalize_action`` back.
    ``Normalizer.identity(state_size, action_size)`` is a placeholder that a saved
    ``state_dict`` fills; ``Normalizer.from_stats(data.normalization_stats(paths))`` the usual one.
    """

    def __init__(
        self,
        qpos_mean: torch.Tensor,
        qpos_std: torch.Tensor,
        action_mean: torch.Tensor,
        action_std: torch.Tensor,
    ) -> None:
        super().__init__()
        for name, value in zip(FIELDS, (qpos_mean, qpos_std, action_mean, action_std), strict=True):
            self.register_buffer(name, torch.as_tensor(value, dtype=torch.float32).clone())

    @classmethod
    def identity(cls, state_size: int, action_size: int) -> Normalizer:
        """Zero mean, unit std: values pass unchanged."""
        return cls(
            torch.zeros(state_size), torch.ones(state_size), torch.zeros(action_size), torch.ones(action_size)
        )

    @classmethod
    def from_stats(cls, stats: Mapping[str, np.ndarray | torch.Tensor]) -> Normalizer:
        """From ``qpos_mean``, ``qpos_std``, ``action_mean``, ``action_std`` arrays."""
        missing = [name for name in FIELDS if name not in stats]
        if missing:
            raise ValueError(f"stats: missing {missing}; expected {list(FIELDS)}")
        return cls(*(torch.as_tensor(np.asarray(stats[name])) for name in FIELDS))

    def normalize_qpos(self, qpos: torch.Tensor) -> torch.Tensor:
        return (qpos - self.qpos_mean) / self.qpos_std

    def normalize_action(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_mean) / self.action_std

    def unnormalize_action(self, action: torch.Tensor) -> torch.Tensor:
        return action * self.action_std + self.action_mean
