"""The Robotic Attention Mamba encoder (paper III-C, single stage for ALOHA).

Each RAM layer, with pre-norm residual blocks:

1. self-attention within each camera's tokens (positions added to queries and keys), so spatial
   features are extracted per view at a cost quadratic only in one view's tokens;
2. a Mamba over all tokens: the latent and proprio tokens followed by every camera's tokens
   (view-major, row-major), bidirectional by default since image tokens have no causal order;
   ``mixer="mamba"`` is Mamba-1 (per-token selective scan), ``mixer="mamba2"`` is Mamba-2 (the
   chunked SSD scan: matmuls within chunks, much faster on CPU for the same sequence);
3. an FFN.

It replaces ACT's transformer encoder (same ``forward(tokens, pos) -> memory`` interface); the
rest of ACT is unchanged. Its cost grows linearly with the number of views.
"""

from __future__ import annotations

import torch
from einops import rearrange
from torch import nn

from aloha_gpa.models.mamba import Mamba
from aloha_gpa.models.mamba2 import Mamba2
from aloha_gpa.models.transformer import attend, feed_forward, make_attention

MIXERS = ("mamba", "mamba2")
"""Sequence mixers of the RAM layer: Mamba-1 (``Mamba``) or Mamba-2 (``Mamba2``)."""


def build_mixer(
    mixer: str, d_model: int, *, d_state: int, d_conv: int, expand: int, bidirectional: bool
) -> Mamba | Mamba2:
    """The RAM's sequence mixer by name (one of :data:`MIXERS`)."""
    if mixer == "mamba":
        return Mamba(d_model, d_state, d_conv, expand, bidirectional=bidirectional)
    if mixer == "mamba2":
        return Mamba2(d_model, d_state, d_conv, expand, bidirectional=bidirectional)
    raise ValueError(f"RAM: unknown mixer {mixer!r}; allowed: {list(MIXERS)}")


class RAMLayer(nn.Module):
    """Per-view attention -> Mamba (``mixer``, see :data:`MIXERS`) over all tokens -> FFN
    (pre-norm residuals)."""

    def __init__(
        self,
        d_model: int,
        n_heads: int,
        dim_feedforward: int,
        dropout: float,
        *,
        d_state: int,
        d_conv: int,
        expand: int,
        bidirectional: bool,
        mixer: str = "mamba",
    ) -> None:
        super().__init__()
        self.attention_norm = nn.LayerNorm(d_model)
        self.view_attention = make_attention(d_model, n_heads, dropout)
        self.mamba_norm = nn.LayerNorm(d_model)
        self.mamba = build_mixer(
            mixer, d_model, d_state=d_state, d_conv=d_conv, expand=expand, bidirectional=bidirectional
        )
        self.ffn_norm = nn.LayerNorm(d_model)
        self.ffn = feed_forward(d_model, dim_feedforward, dropout, activation=nn.GELU)
        self.dropout = nn.Dropout(dropout)

    def attend_within_views(self, views: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """(B * V, T, d) image tokens of each view, (T, d) positions -> the same, updated."""
        normed = self.attention_norm(views)
        q = k = normed + pos
        return views + self.dropout(attend(self.view_attention, q, k, normed))

    def forward(self, prefix: torch.Tensor, views: torch.Tensor, view_pos: torch.Tensor) -> tuple:
        """prefix (B, P, d), views (B, V, T, d), view_pos (T, d) -> updated (prefix, views)."""
        batch, n_views = views.shape[:2]
        views = self.attend_within_views(rearrange(views, "b v t d -> (b v) t d"), view_pos)
        sequence = torch.cat([prefix, rearrange(views, "(b v) t d -> b (v t) d", b=batch)], dim=1)
        sequence = sequence + self.dropout(self.mamba(self.mamba_norm(sequence)))
        sequence = sequence + self.dropout(self.ffn(self.ffn_norm(sequence)))
        prefix_size = prefix.shape[1]
        views = rearrange(sequence[:, prefix_size:], "b (v t) d -> b v t d", v=n_views)
        return sequence[:, :prefix_size], views


class RAMEncoder(nn.Module):
    """A stack of RAM layers with ACT's encoder interface.

    ``forward(tokens (B, P + V*T, d), pos (P + V*T, d)) -> (B, P + V*T, d)``, where the first
    ``n_prefix`` tokens are the latent and proprio tokens and the rest are ``n_views`` cameras'
    tokens, view-major (as ``ImageTokenizer`` lays them out). ``mixer`` picks Mamba-1 or Mamba-2
    (:data:`MIXERS`); ``d_state`` is the state size of either (Mamba-2 usually takes 64, 16 works);
    Mamba-2 uses 64-channel heads, so ``expand * d_model`` must divide by 64.
    """

    def __init__(
        self,
        d_model: int,
        *,
        n_views: int,
        n_layers: int = 4,
        n_heads: int = 8,
        dim_feedforward: int = 3200,
        dropout: float = 0.1,
        n_prefix: int = 2,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        bidirectional: bool = True,
        mixer: str = "mamba",
    ) -> None:
        super().__init__()
        if n_views < 1 or n_layers < 1 or n_prefix < 0:
            raise ValueError(
                f"RAMEncoder: expected n_views >= 1, n_layers >= 1, n_prefix >= 0, got "
                f"n_views={n_views}, n_layers={n_layers}, n_prefix={n_prefix}"
            )
        self.n_views, self.n_prefix = n_views, n_prefix
        self.layers = nn.ModuleList(
            RAMLayer(
                d_model,
                n_heads,
                dim_feedforward,
                dropout,
                d_state=d_state,
                d_conv=d_conv,
                expand=expand,
                bidirectional=bidirectional,
                mixer=mixer,
            )
            for _ in range(n_layers)
        )
        self.norm = nn.LayerNorm(d_model)

    def forward(self, tokens: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        image_tokens = tokens.shape[1] - self.n_prefix
        if image_tokens <= 0 or image_tokens % self.n_views:
            raise ValueError(
                f"RAMEncoder: {tokens.shape[1]} tokens do not split into {self.n_prefix} prefix tokens "
                f"and {self.n_views} equal views"
            )
        per_view = image_tokens // self.n_views
        view_pos = pos[self.n_prefix : self.n_prefix + per_view]  # every view has the same grid
        prefix = tokens[:, : self.n_prefix]
        views = rearrange(tokens[:, self.n_prefix :], "b (v t) d -> b v t d", v=self.n_views)
        for layer in self.layers:
            prefix, views = layer(prefix, views, view_pos)
        return self.norm(torch.cat([prefix, rearrange(views, "b v t d -> b (v t) d")], dim=1))
