"""The policy interface shared by ``act``, ``ram``, ``gpa_act`` and ``gpa_ram``.

A policy owns its network and its ``Normalizer`` (saved in its state_dict), so it takes raw
observations and returns raw actions:

- ``reset()`` at the start of an episode;
- ``select_action(obs) -> (B, action_size)``: from a queue of the first ``n_action_steps`` actions
  of the last chunk, or by temporal ensembling of a fresh chunk every step;
- ``predict_action_chunk(obs) -> (B, k, action_size)``;
- ``forward(batch) -> (loss, metrics)`` on a ``DemoDataset`` batch.

``obs`` / ``batch`` hold ``images`` (B, n_cameras, 3, H, W) uint8 and ``qpos`` (B, state_size); a
batch also ``action`` (B, k, action_size) and ``is_pad`` (B, k) (keys: ``aloha_gpa.batch``). With
``bf16=True`` the network runs under bf16 autocast (the Mamba scan and the loss stay in fp32);
inference then uses cached bf16 copies of the matmul weights (``Bf16Weights``: the same numbers
autocast would cast to, without casting them again for every chunk). With ``compile=True``
inference runs the network compiled by ``torch.compile`` with frozen weights
(``CompiledInference``); training always runs it eagerly.
"""

from __future__ import annotations

from collections import deque
from contextlib import AbstractContextManager
from dataclasses import dataclass

import torch
from torch import nn

from aloha_gpa import batch as keys
from aloha_gpa.models.bf16_weights import Bf16Weights
from aloha_gpa.models.chunk.act import ACT, act_loss
from aloha_gpa.models.chunk.ensembling import TemporalEnsembler
from aloha_gpa.models.compiled_inference import CompiledInference
from aloha_gpa.models.normalizer import Normalizer


@dataclass
class InferenceConfig:
    """How a policy turns chunks into actions, and its numeric precision.

    Attributes:
        n_action_steps: actions executed from each chunk when not ensembling (1 .. chunk size;
            ``None``: the whole chunk, as ACT without ensembling).
        temporal_ensemble: ACT's ensembling coefficient m; when set, a chunk is predicted every
            step and the overlapping predictions are averaged (``n_action_steps`` is then 1 in
            effect); ``None`` executes chunks from the queue.
        bf16: run the network under bf16 autocast on its device.
        compile: predict chunks with the network compiled by ``torch.compile`` (inductor, weights
            frozen as constants; the first chunk compiles, tens of seconds on a CPU, and any
            weight change compiles again); outputs equal the eager network's up to rounding.
    """

    n_action_steps: int | None = None
    temporal_ensemble: float | None = None
    bf16: bool = False
    compile: bool = False


class Policy(nn.Module):
    """A chunk policy around an :class:`ACT` network (any encoder / fusion)."""

    def __init__(self, name: str, network: ACT, normalizer: Normalizer, inference: InferenceConfig) -> None:
        super().__init__()
        chunk = network.config.chunk_size
        self.n_action_steps = chunk if inference.n_action_steps is None else inference.n_action_steps
        if not 1 <= self.n_action_steps <= chunk:
            raise ValueError(
                f"n_action_steps: expected 1..{chunk} (the chunk size), got {self.n_action_steps}"
            )
        self.name, self.network, self.normalizer, self.inference = name, network, normalizer, inference
        self._ensembler = (
            TemporalEnsembler(inference.temporal_ensemble, chunk)
            if inference.temporal_ensemble is not None
            else None
        )
        self._queue: deque[torch.Tensor] = deque()
        self.last_chunk: torch.Tensor | None = None  # the latest predicted raw chunk, for logging
        self._bf16_weights = Bf16Weights(network)
        self._compiled = CompiledInference(network) if inference.compile else None

    def _precision(self) -> AbstractContextManager:
        """bf16 autocast when configured, with the cached bf16 weights at inference, except for
        compiled inference (inductor freezes and casts the weights itself)."""
        device = next(self.parameters()).device.type
        if self._compiled is not None and not torch.is_grad_enabled():
            return torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=self.inference.bf16)
        return self._bf16_weights.autocast(device, self.inference.bf16)

    def reset(self) -> None:
        """Clear the action queue and the ensembler."""
        self._queue.clear()
        self.last_chunk = None
        if self._ensembler is not None:
            self._ensembler.reset()

    def needs_frames(self) -> bool:
        """Whether the next ``select_action`` looks at the observation's images: it predicts a
        chunk when ensembling or when the queue is empty, and only pops the queue otherwise."""
        return self._ensembler is not None or not self._queue

    @torch.no_grad()
    def predict_action_chunk(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw actions (B, k, action_size) for the current observation (z = 0)."""
        qpos = self.normalizer.normalize_qpos(obs[keys.QPOS].float())
        network = self.network if self._compiled is None else self._compiled
        with self._precision():
            chunk, _ = network(obs[keys.IMAGES], qpos)
        self.last_chunk = self.normalizer.unnormalize_action(chunk.float())
        return self.last_chunk

    @torch.no_grad()
    def select_action(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """The action (B, action_size) to execute now."""
        if self._ensembler is not None:
            return self._ensembler(self.predict_action_chunk(obs))
        if not self._queue:
            chunk = self.predict_action_chunk(obs)
            self._queue.extend(chunk[:, : self.n_action_steps].unbind(dim=1))
        return self._queue.popleft()

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss (normalised actions, masked L1 + KL) and its metrics."""
        qpos = self.normalizer.normalize_qpos(batch[keys.QPOS].float())
        target = self.normalizer.normalize_action(batch[keys.ACTION].float())
        is_pad = batch[keys.IS_PAD]
        with self._precision():
            predicted, posterior = self.network(batch[keys.IMAGES], qpos, target, is_pad)
        if posterior is not None:
            posterior = (posterior[0].float(), posterior[1].float())
        return act_loss(predicted.float(), target, is_pad, posterior, self.network.config.kl_weight)
