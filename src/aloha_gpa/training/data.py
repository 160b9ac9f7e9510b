"""Training data: a family's datasets, and the batch order a resumed (or distributed) run reproduces."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch.utils.data import Dataset, Sampler

from aloha_gpa.models import Normalizer


@dataclass
class TrainingData:
    """A family's datasets and what building its policy needs from them (the normaliser)."""

    train: Dataset
    val: Dataset
    normalizer: Normalizer | None = None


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
