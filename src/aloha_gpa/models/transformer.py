"""Transformer layers shared by ACT, the RAM encoder and PLoFusion (DETR / ACT style).

Post-norm layers whose positions are added to queries and keys only, in every layer, as in DETR
and the original ACT; attention runs sequence-first on contiguous tensors (:func:`attend`).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def sinusoid_table(length: int, dim: int) -> torch.Tensor:
    """Fixed 1-D sine/cosine position table (length, dim), as ACT's CVAE encoder uses."""
    position = torch.arange(length, dtype=torch.float32)[:, None]
    frequency = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(position * frequency)
    table[:, 1::2] = torch.cos(position * frequency[: dim // 2])
    return table


def feed_forward(
    d_model: int, dim_feedforward: int, dropout: float, activation: type[nn.Module] = nn.ReLU
) -> nn.Sequential:
    """The position-wise FFN: Linear -> activation (ACT: ReLU) -> Dropout -> Linear."""
    return nn.Sequential(
        nn.Linear(d_model, dim_feedforward),
        activation(),
        nn.Dropout(dropout),
        nn.Linear(dim_feedforward, d_model),
    )


def make_attention(d_model: int, n_heads: int, dropout: float) -> nn.MultiheadAttention:
    """A sequence-first ``nn.MultiheadAttention``, to be called through :func:`attend`."""
    return nn.MultiheadAttention(d_model, n_heads, dropout=dropout)


def attend(
    attention: nn.MultiheadAttention,
    query: torch.Tensor,
    key: torch.Tensor,
    value: torch.Tensor,
    key_padding_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Batch-first (B, L, d) attention through a sequence-first module on contiguous inputs.

    ``batch_first=True`` makes the module project transposed views, and torch's CPU bf16 linear on
    those ran ~200x slower at batch > 1 (250 ms instead of 1 ms at 2 x 300 tokens, d 512).
    """
    q = query.transpose(0, 1).contiguous()
    k = q if key is query else key.transpose(0, 1).contiguous()
    v = k if value is key else value.transpose(0, 1).contiguous()
    out = attention(q, k, v, key_padding_mask=key_padding_mask, need_weights=False)[0]
    return out.transpose(0, 1).contiguous()


class EncoderLayer(nn.Module):
    """Post-norm self-attention + FFN layer; positions are added to queries and keys only."""

    def __init__(self, d_model: int, n_heads: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = make_attention(d_model, n_heads, dropout)
        self.ffn = feed_forward(d_model, dim_feedforward, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.dropout1, self.dropout2 = nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, key_padding_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        q = k = x + pos
        attended = attend(self.self_attn, q, k, x, key_padding_mask)
        x = self.norm1(x + self.dropout1(attended))
        return self.norm2(x + self.dropout2(self.ffn(x)))


class TransformerEncoder(nn.Module):
    """ACT's encoder: a stack of :class:`EncoderLayer`; ``forward(tokens, pos) -> memory``."""

    def __init__(
        self, n_layers: int, d_model: int, n_heads: int, dim_feedforward: int, dropout: float
    ) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            EncoderLayer(d_model, n_heads, dim_feedforward, dropout) for _ in range(n_layers)
        )

    def forward(
        self, tokens: torch.Tensor, pos: torch.Tensor, key_padding_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        for layer in self.layers:
            tokens = layer(tokens, pos, key_padding_mask)
        return tokens


class DecoderLayer(nn.Module):
    """Post-norm self-attention over the queries, cross-attention to the memory, FFN."""

    def __init__(self, d_model: int, n_heads: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = make_attention(d_model, n_heads, dropout)
        self.cross_attn = make_attention(d_model, n_heads, dropout)
        self.ffn = feed_forward(d_model, dim_feedforward, dropout)
        self.norms = nn.ModuleList(nn.LayerNorm(d_model) for _ in range(3))
        self.dropouts = nn.ModuleList(nn.Dropout(dropout) for _ in range(3))

    def forward(
        self, x: torch.Tensor, memory: torch.Tensor, query_pos: torch.Tensor, memory_pos: torch.Tensor
    ) -> torch.Tensor:
        q = k = x + query_pos
        x = self.norms[0](x + self.dropouts[0](attend(self.self_attn, q, k, x)))
        attended = attend(self.cross_attn, x + query_pos, memory + memory_pos, memory)
        x = self.norms[1](x + self.dropouts[1](attended))
        return self.norms[2](x + self.dropouts[2](self.ffn(x)))
