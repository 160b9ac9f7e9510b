"""ACT (Zhao et al., 2023): a CVAE whose decoder is a DETR-style transformer over image tokens.

Training: a CVAE encoder reads [CLS, qpos, k actions] and gives the posterior of a 32-d style
latent z. The transformer encoder reads [z, qpos] tokens plus the image tokens; the decoder's k
learned queries cross-attend to its memory and an action head turns them into the chunk.
Inference: z = 0. Position embeddings are added to queries and keys in every attention layer,
as in DETR and the original ACT. Inputs and outputs here are normalised; the policy wrapper
normalises raw values with the ``Normalizer``.

The encoder is pluggable: anything with ``forward(tokens (B, S, d), pos (S, d)) -> (B, S, d)``
(``TransformerEncoder`` here, ``ram.RAMEncoder``); so is an optional fusion stage between encoder
and decoder, ``forward(memory, pos, images) -> memory`` (``gpa.GraspAugmentation``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from aloha_gpa.models.backbones import ImageTokenizer
from aloha_gpa.models.transformer import DecoderLayer, TransformerEncoder, sinusoid_table


@dataclass
class ACTConfig:
    """ACT's hyper-parameters (defaults: the original sim setting).

    Attributes:
        state_size: width of qpos (the suite's ``state_sizes[mode]``; ALOHA: 14).
        action_size: width of one action (the suite's ``action_sizes[mode]``; ALOHA joint: 14).
        chunk_size: actions predicted per query (k).
        cameras: camera names, in the order images are stacked.
        d_model: transformer width.
        n_heads: attention heads.
        dim_feedforward: FFN width.
        n_encoder_layers: layers of the transformer encoder.
        n_decoder_layers: decoder layers; the original builds 7 but only uses the first, so 1
            reproduces its effective model.
        n_vae_encoder_layers: layers of the CVAE encoder.
        latent_dim: size of the style latent z.
        dropout: dropout in every transformer layer.
        kl_weight: weight of the KL term.
        use_vae: train with the CVAE (False: z = 0 always, no KL).
        frozen_batchnorm: freeze the ResNet's BatchNorm (sensible with pretrained weights).
        backbone_weights: optional local ResNet18 weights file.
    """

    state_size: int
    action_size: int
    chunk_size: int = 100
    cameras: tuple[str, ...] = ("top",)
    d_model: int = 512
    n_heads: int = 8
    dim_feedforward: int = 3200
    n_encoder_layers: int = 4
    n_decoder_layers: int = 1
    n_vae_encoder_layers: int = 4
    latent_dim: int = 32
    dropout: float = 0.1
    kl_weight: float = 10.0
    use_vae: bool = True
    frozen_batchnorm: bool = False
    backbone_weights: str | None = None

    def __post_init__(self) -> None:
        positive = (
            "state_size",
            "action_size",
            "chunk_size",
            "d_model",
            "n_heads",
            "dim_feedforward",
            "n_encoder_layers",
            "n_decoder_layers",
            "n_vae_encoder_layers",
            "latent_dim",
        )
        bad = {name: getattr(self, name) for name in positive if getattr(self, name) < 1}
        if bad:
            raise ValueError(f"ACTConfig: expected positive values, got {bad}")
        if self.d_model % self.n_heads or self.d_model % 4:
            raise ValueError(
                f"ACTConfig: d_model must divide by n_heads and by 4, got d_model={self.d_model}, "
                f"n_heads={self.n_heads}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"ACTConfig: dropout must lie in [0, 1), got {self.dropout}")
        if self.kl_weight < 0:
            raise ValueError(f"ACTConfig: kl_weight must be >= 0, got {self.kl_weight}")
        if not self.cameras:
            raise ValueError("ACTConfig: cameras must name at least one camera")
        self.cameras = tuple(self.cameras)


class ACT(nn.Module):
    """The ACT network on normalised inputs.

    ``forward(images, qpos, actions=None, is_pad=None)`` takes images (B, n_cameras, 3, H, W)
    (uint8 or [0, 1] float), normalised qpos (B, state_size) and, for training, normalised
    actions (B, k, action_size) with their padding mask; returns the predicted chunk
    (B, k, action_size) and (mu, logvar) of the latent, or ``None`` at inference.
    """

    def __init__(
        self, config: ACTConfig, encoder: nn.Module | None = None, fusion: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.config = config
        d = config.d_model
        self.tokenizer = ImageTokenizer(
            d, frozen_batchnorm=config.frozen_batchnorm, weights=config.backbone_weights
        )
        # CVAE encoder over [CLS, qpos, actions].
        self.vae_cls = nn.Embedding(1, d)
        self.vae_qpos = nn.Linear(config.state_size, d)
        self.vae_action = nn.Linear(config.action_size, d)
        self.vae_encoder = TransformerEncoder(
            config.n_vae_encoder_layers, d, config.n_heads, config.dim_feedforward, config.dropout
        )
        self.vae_latent = nn.Linear(d, 2 * config.latent_dim)
        self.register_buffer("vae_pos", sinusoid_table(2 + config.chunk_size, d), persistent=False)
        # Transformer encoder over [latent, qpos] + image tokens, then the decoder.
        self.latent_proj = nn.Linear(config.latent_dim, d)
        self.qpos_proj = nn.Linear(config.state_size, d)
        self.proprio_pos = nn.Embedding(2, d)
        self.encoder = encoder or TransformerEncoder(
            config.n_encoder_layers, d, config.n_heads, config.dim_feedforward, config.dropout
        )
        self.decoder_layers = nn.ModuleList(
            DecoderLayer(d, config.n_heads, config.dim_feedforward, config.dropout)
            for _ in range(config.n_decoder_layers)
        )
        self.fusion = fusion  # GPA: forward(memory, pos, images) -> memory; None for plain ACT
        self.decoder_norm = nn.LayerNorm(d)
        self.query_pos = nn.Embedding(config.chunk_size, d)
        self.action_head = nn.Linear(d, config.action_size)

    def encode_latent(
        self, qpos: torch.Tensor, actions: torch.Tensor, is_pad: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior (mu, logvar) of the latent, each (B, latent_dim)."""
        batch = qpos.shape[0]
        tokens = torch.cat(
            [
                self.vae_cls.weight.expand(batch, 1, -1),
                self.vae_qpos(qpos)[:, None],
                self.vae_action(actions),
            ],
            dim=1,
        )  # (B, 2 + k, d)
        never_padded = torch.zeros(batch, 2, dtype=torch.bool, device=is_pad.device)
        mask = torch.cat([never_padded, is_pad.bool()], dim=1)
        cls = self.vae_encoder(tokens, self.vae_pos.to(tokens.dtype), key_padding_mask=mask)[:, 0]
        mu, logvar = self.vae_latent(cls).chunk(2, dim=-1)
        return mu, logvar

    def forward(
        self,
        images: torch.Tensor,
        qpos: torch.Tensor,
        actions: torch.Tensor | None = None,
        is_pad: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
        batch = qpos.shape[0]
        posterior = None
        if self.config.use_vae and actions is not None:
            if is_pad is None:
                is_pad = torch.zeros(actions.shape[:2], dtype=torch.bool, device=actions.device)
            mu, logvar = self.encode_latent(qpos, actions, is_pad)
            latent = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)
            posterior = (mu, logvar)
        else:
            latent = qpos.new_zeros(batch, self.config.latent_dim)
        image_tokens, image_pos = self.tokenizer(images)  # (B, S, d), (S, d)
        proprio = torch.stack([self.latent_proj(latent), self.qpos_proj(qpos)], dim=1)  # (B, 2, d)
        tokens = torch.cat([proprio, image_tokens.to(proprio.dtype)], dim=1)
        pos = torch.cat([self.proprio_pos.weight, image_pos.to(self.proprio_pos.weight.dtype)], dim=0)
        memory = self.encoder(tokens, pos)
        if self.fusion is not None:
            memory = self.fusion(memory, pos, images)
        queries = torch.zeros(batch, self.config.chunk_size, self.config.d_model, device=memory.device)
        queries = queries.to(memory.dtype)
        for layer in self.decoder_layers:
            queries = layer(queries, memory, self.query_pos.weight, pos)
        return self.action_head(self.decoder_norm(queries)), posterior


def act_loss(
    predicted: torch.Tensor,
    target: torch.Tensor,
    is_pad: torch.Tensor,
    posterior: tuple[torch.Tensor, torch.Tensor] | None,
    kl_weight: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Masked L1 (mean over the non-padded entries, unlike the original) + kl_weight * KL."""
    valid = (~is_pad.bool())[..., None].expand_as(target).to(predicted.dtype)
    l1 = (F.l1_loss(predicted, target, reduction="none") * valid).sum() / valid.sum().clamp(min=1)
    kl = predicted.new_zeros(())
    if posterior is not None:
        mu, logvar = posterior
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()
    loss = l1 + kl_weight * kl
    return loss, {"l1": float(l1.detach()), "kl": float(kl.detach()), "loss": float(loss.detach())}
