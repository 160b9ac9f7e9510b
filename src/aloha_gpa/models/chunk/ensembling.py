"""ACT's temporal ensembling: average every prediction made for the current step.

A chunk predicted at step s covers steps s .. s+k-1. At step t the ensembler takes, from every
stored chunk that covers t, its entry for t, and averages them with weights exp(-m * i), i = 0
for the oldest prediction (ACT's convention). Chunks are indexed by the step they were made at,
never by testing stored values against zero, so an exact-zero action counts like any other.
"""

from __future__ import annotations

from collections import deque

import torch


class TemporalEnsembler:
    """Call once per control step with the new chunk (B, k, A); returns the action (B, A)."""

    def __init__(self, coefficient: float, chunk_size: int) -> None:
        if coefficient < 0:
            raise ValueError(f"temporal ensembling coefficient must be >= 0, got {coefficient}")
        self.coefficient, self.chunk_size = coefficient, chunk_size
        self.reset()

    def reset(self) -> None:
        """Forget every stored chunk (call at the start of an episode)."""
        self._chunks: deque[tuple[int, torch.Tensor]] = deque()
        self._step = 0

    def __call__(self, chunk: torch.Tensor) -> torch.Tensor:
        if chunk.shape[1] != self.chunk_size:
            raise ValueError(f"chunk: expected {self.chunk_size} steps, got shape {tuple(chunk.shape)}")
        self._chunks.append((self._step, chunk))
        while self._chunks[0][0] + self.chunk_size <= self._step:  # no longer covers this step
            self._chunks.popleft()
        entries = torch.stack([c[:, self._step - start] for start, c in self._chunks])  # (n, B, A)
        weights = torch.exp(-self.coefficient * torch.arange(len(entries), dtype=entries.dtype))
        weights = (weights / weights.sum()).to(entries.device)
        self._step += 1
        return torch.einsum("n,nba->ba", weights, entries)
