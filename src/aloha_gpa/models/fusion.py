"""PLoFusion (paper III-D): frozen grasp features fused into a policy's tokens, location by location.

Both families use it: the chunk policies fuse the grasp trunk's feature map with the image tokens
before the decoder; the keyframe policies fuse the detector's fine-stage features with the fine
stage's tokens before every prediction head.
"""

from __future__ import annotations

import torch
from torch import nn

from aloha_gpa.models.backbones import TRUNK_CHANNELS
from aloha_gpa.models.transformer import TransformerEncoder


class PLoFusion(nn.Module):
    """Fuse frozen grasp features into the encoder memory, location by location.

    ``forward(memory (B, P + S, d), pos (P + S, d), grasp (B, S, 512))``: the S image tokens are
    concatenated with the grasp features at the same grid location and projected to d; then
    ``n_layers`` self-attention layers run over [prefix tokens, fused tokens].
    """

    def __init__(
        self,
        d_model: int,
        *,
        n_prefix: int = 2,
        n_layers: int = 1,
        n_heads: int = 8,
        dim_feedforward: int = 3200,
        dropout: float = 0.1,
        grasp_channels: int = TRUNK_CHANNELS,
    ) -> None:
        super().__init__()
        self.n_prefix = n_prefix
        self.project = nn.Linear(d_model + grasp_channels, d_model)
        self.attention = TransformerEncoder(n_layers, d_model, n_heads, dim_feedforward, dropout)

    def forward(self, memory: torch.Tensor, pos: torch.Tensor, grasp: torch.Tensor) -> torch.Tensor:
        prefix, image = memory[:, : self.n_prefix], memory[:, self.n_prefix :]
        if grasp.shape[1] != image.shape[1]:
            raise ValueError(
                f"PLoFusion: {grasp.shape[1]} grasp locations for {image.shape[1]} image tokens; "
                "the detector and the policy must see the same cameras at the same size"
            )
        fused = self.project(torch.cat([image, grasp.to(image.dtype)], dim=-1))
        return self.attention(torch.cat([prefix, fused], dim=1), pos)
