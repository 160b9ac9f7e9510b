"""One stage of the coarse-to-fine keyframe policy: the RVT-2 multi-view transformer, or C2F-RAM.

Both networks share everything but the body (research note a.4): per-view patchify, proprio
concatenated to every patch token, a learned position per image token, language tokens, the
in/out projections and the convex-upsampled heatmap. The bodies:

- ``rvt2``: ``depth // 2`` pre-norm attention layers within each view, then ``depth // 2`` over
  [language + all image tokens] (RVT ``self_cross_ver=1``);
- ``c2f_ram``: ``depth`` RAM layers (per-view attention, then Mamba over [language, proprio token,
  all image tokens], then FFN) and a final LayerNorm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from einops import rearrange
from torch import Tensor, nn

from aloha_gpa.models.keyframe.heads import ConvexUpsample
from aloha_gpa.models.ram import MIXERS, RAMLayer
from aloha_gpa.models.transformer import attend, make_attention

STAGE_NETWORKS = ("rvt2", "c2f_ram")
"""Bodies of :class:`StageNetwork`."""


@dataclass(frozen=True)
class StageConfig:
    """Sizes of one stage; RVT-2's defaults (224 px, 14 px patches, 8 layers of width 512).

    ``mixer``, ``d_state``, ``d_conv``, ``expand`` and ``bidirectional`` only matter for
    ``c2f_ram`` (Mamba-2 needs ``expand * d_model`` divisible by 64).
    """

    network: str
    resolution: int = 224
    patch_size: int = 14
    in_channels: int = 10
    im_channels: int = 64
    proprio_dim: int = 4
    d_model: int = 512
    n_heads: int = 8
    depth: int = 8
    dim_feedforward: int = 2048
    dropout: float = 0.1
    language_width: int = 512
    n_views: int = 3
    mixer: str = "mamba"
    d_state: int = 16
    d_conv: int = 4
    expand: int = 2
    bidirectional: bool = True

    def __post_init__(self) -> None:
        if self.network not in STAGE_NETWORKS:
            raise ValueError(
                f"StageConfig.network: unknown {self.network!r}; allowed: {list(STAGE_NETWORKS)}"
            )
        if self.resolution % self.patch_size:
            raise ValueError(
                f"StageConfig.resolution: {self.resolution} is not divisible by patch_size {self.patch_size}"
            )
        if self.depth < 1:
            raise ValueError(f"StageConfig.depth: must be >= 1, got {self.depth}")
        if self.network == "rvt2" and self.depth % 2:
            raise ValueError(
                f"StageConfig.depth: rvt2 splits it into two halves, must be even, got {self.depth}"
            )
        if self.mixer not in MIXERS:
            raise ValueError(f"StageConfig.mixer: unknown {self.mixer!r}; allowed: {list(MIXERS)}")

    @property
    def grid(self) -> int:
        """Tokens per side of a view's token grid."""
        return self.resolution // self.patch_size


LEAKY_SLOPE = 0.02
"""RVT's ``LRELU_SLOPE``, the slope of every leaky ReLU in its stage network."""


class TokenGroupNorm(nn.GroupNorm):
    """RVT's ``norm_layer1d("group")`` on tokens: GroupNorm over the last (channel) axis of (..., C)."""

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x.reshape(-1, x.shape[-1])).view_as(x)


def _groups(channels: int) -> int:
    """RVT's group count, 4 (fewer where the channels do not divide: tiny test sizes)."""
    return math.gcd(4, channels)


def _leaky_init(layer: nn.Linear | nn.Conv2d) -> nn.Linear | nn.Conv2d:
    """RVT's init of a layer followed by a leaky ReLU: Kaiming-uniform for its slope, zero bias."""
    nn.init.kaiming_uniform_(layer.weight, a=LEAKY_SLOPE, nonlinearity="leaky_relu")
    nn.init.zeros_(layer.bias)
    return layer


def _linear_init(layer: nn.Linear) -> nn.Linear:
    """RVT's init of a layer without activation (``fc_bef_attn`` / ``fc_aft_attn``): Xavier, zero bias."""
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def _dense_block(in_features: int, out_features: int) -> nn.Sequential:
    """RVT's ``DenseBlock(norm="group", activation="lrelu")`` on tokens (..., in_features)."""
    return nn.Sequential(
        _leaky_init(nn.Linear(in_features, out_features)),
        TokenGroupNorm(_groups(out_features), out_features),
        nn.LeakyReLU(LEAKY_SLOPE),
    )


@dataclass
class StageOutput:
    """``heatmaps`` (B, V, R, R) logits; ``features`` (B, V, 2 * im_channels, h, w) token maps."""

    heatmaps: Tensor
    features: Tensor


class GEGLUFeedForward(nn.Module):
    """RVT's ``FeedForward``: Linear(d, 2 * hidden) -> value * GELU(gate) -> Linear(hidden, d), no dropout."""

    def __init__(self, d_model: int, hidden: int) -> None:
        super().__init__()
        self.project_in = nn.Linear(d_model, 2 * hidden)
        self.project_out = nn.Linear(hidden, d_model)

    def forward(self, x: Tensor) -> Tensor:
        value, gate = self.project_in(x).chunk(2, dim=-1)
        return self.project_out(value * nn.functional.gelu(gate))


class PreNormLayer(nn.Module):
    """RVT's layer (``rvt/mvt/attn.py``): pre-norm self-attention and pre-norm GEGLU feed-forward,
    each with a residual: (B, L, d) -> (B, L, d). ``dropout`` acts on the attention probabilities
    only (RVT's ``attn_dropout``); the feed-forward and the residuals have none, as in RVT."""

    def __init__(self, d_model: int, n_heads: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.attention_norm = nn.LayerNorm(d_model)
        self.attention = make_attention(d_model, n_heads, dropout)
        self.ffn_norm = nn.LayerNorm(d_model)
        self.ffn = GEGLUFeedForward(d_model, dim_feedforward)

    def forward(self, x: Tensor, key_padding_mask: Tensor | None = None) -> Tensor:
        normed = self.attention_norm(x)
        x = x + attend(self.attention, normed, normed, normed, key_padding_mask)
        return x + self.ffn(self.ffn_norm(x))


class RVT2Body(nn.Module):
    """Half the layers within each view, then half over [language + all views] (``self_cross_ver=1``)."""

    def __init__(self, config: StageConfig) -> None:
        super().__init__()
        half = config.depth // 2
        args = (config.d_model, config.n_heads, config.dim_feedforward, config.dropout)
        self.view_layers = nn.ModuleList(PreNormLayer(*args) for _ in range(half))
        self.joint_layers = nn.ModuleList(PreNormLayer(*args) for _ in range(half))

    def forward(self, views: Tensor, language: Tensor, proprio: Tensor) -> Tensor:
        """views (B, V, T, d), language (B, L, d); proprio is unused (it is in every token)."""
        batch, n_views = views.shape[:2]
        tokens = rearrange(views, "b v t d -> (b v) t d")
        for layer in self.view_layers:
            tokens = layer(tokens)
        sequence = torch.cat([language, rearrange(tokens, "(b v) t d -> b (v t) d", b=batch)], dim=1)
        for layer in self.joint_layers:
            sequence = layer(sequence)
        return rearrange(sequence[:, language.shape[1] :], "b (v t) d -> b v t d", v=n_views)


class C2fRAMBody(nn.Module):
    """RAM layers over prefix [language, proprio token] and the views, then a LayerNorm on the views.

    Token positions were already added before the body, so the RAM layers' ``view_pos`` is zero.
    """

    def __init__(self, config: StageConfig) -> None:
        super().__init__()
        self.proprio_token = nn.Linear(config.proprio_dim, config.d_model)
        self.layers = nn.ModuleList(
            RAMLayer(
                config.d_model,
                config.n_heads,
                config.dim_feedforward,
                config.dropout,
                d_state=config.d_state,
                d_conv=config.d_conv,
                expand=config.expand,
                bidirectional=config.bidirectional,
                mixer=config.mixer,
            )
            for _ in range(config.depth)
        )
        self.norm = nn.LayerNorm(config.d_model)

    def forward(self, views: Tensor, language: Tensor, proprio: Tensor) -> Tensor:
        """views (B, V, T, d), language (B, L, d), proprio (B, proprio_dim) -> views."""
        prefix = torch.cat([language, self.proprio_token(proprio)[:, None]], dim=1)
        view_pos = views.new_zeros(views.shape[2:])
        for layer in self.layers:
            prefix, views = layer(prefix, views, view_pos)
        return self.norm(views)


class StageNetwork(nn.Module):
    """One stage: ``forward(images, proprio, language) -> StageOutput`` (see the module docstring).

    images (B, V, in_channels, R, R) renders, proprio (B, proprio_dim), language
    (B, L, language_width) token embeddings.
    """

    def __init__(self, config: StageConfig) -> None:
        super().__init__()
        self.config = config
        im, channels = config.im_channels, 2 * config.im_channels
        patch = nn.Conv2d(config.in_channels, im, config.patch_size, stride=config.patch_size)
        self.patchify = nn.Sequential(
            _leaky_init(patch), nn.GroupNorm(_groups(im), im), nn.LeakyReLU(LEAKY_SLOPE)
        )
        self.proprio_in = _dense_block(config.proprio_dim, im)
        self.image_pos = nn.Parameter(torch.randn(config.n_views * config.grid**2, channels))
        self.language_in = _dense_block(config.language_width, channels)
        self.fc_in = _linear_init(nn.Linear(channels, config.d_model))
        self.body = RVT2Body(config) if config.network == "rvt2" else C2fRAMBody(config)
        self.fc_out = _linear_init(nn.Linear(config.d_model, channels))
        self.heatmap = ConvexUpsample(channels, 1, up_ratio=config.patch_size)

    def forward(self, images: Tensor, proprio: Tensor, language: Tensor) -> StageOutput:
        features = self.encode(images, proprio, language)
        return StageOutput(heatmaps=self.upsample(features), features=features)

    def encode(self, images: Tensor, proprio: Tensor, language: Tensor) -> Tensor:
        """The token feature maps (B, V, 2 * im_channels, h, w) of the renders."""
        batch, n_views = images.shape[:2]
        grid = self.config.grid
        patches = self.patchify(images.flatten(0, 1))  # (B*V, im, h, w)
        patches = rearrange(patches, "(b v) c h w -> b v (h w) c", b=batch)
        proprio_features = self.proprio_in(proprio)[:, None, None].expand(-1, n_views, grid * grid, -1)
        tokens = torch.cat([patches, proprio_features], dim=-1)
        tokens = tokens + self.image_pos.view(n_views, grid * grid, -1)
        views = self.body(self.fc_in(tokens), self.fc_in(self.language_in(language)), proprio)
        return rearrange(self.fc_out(views), "b v (h w) c -> b v c h w", h=grid)

    def upsample(self, features: Tensor) -> Tensor:
        """Heatmap logits (B, V, R, R) from token feature maps (B, V, C, h, w) (convex upsampling)."""
        batch, n_views = features.shape[:2]
        resolution = self.config.resolution
        return self.heatmap(features.flatten(0, 1)).view(batch, n_views, resolution, resolution)
