"""Language token embeddings for the keyframe policy: a small learned encoder, or frozen CLIP.

RVT-2 prepends CLIP RN50's 77 x 512 token embeddings (after ``ln_final``) to the image tokens.
The learned encoder gives the same kind of output, contextual per-token embeddings of fixed
length, from a hashed word vocabulary, so no pretrained weights are needed.
"""

from __future__ import annotations

import os
import re
import zlib
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

from aloha_gpa.models.keyframe.stages import PreNormLayer

LANGUAGE_ENCODERS = ("learned", "clip")
"""Kinds accepted by :func:`build_language_encoder`."""

CLIP_WIDTH = 512
CLIP_TOKENS = 77

_WORD = re.compile(r"[a-z0-9]+")


def tokenize(texts: Sequence[str], max_tokens: int, vocab_size: int) -> Tensor:
    """Hashed word ids (B, max_tokens) int64; 0 pads, longer texts are truncated.

    Words are the lowercase ``[a-z0-9]+`` runs; a word's id is ``1 + crc32(word) % (vocab_size - 1)``,
    stable across processes (unlike ``hash``).
    """
    if max_tokens < 1 or vocab_size < 2:
        raise ValueError(
            f"tokenize: needs max_tokens >= 1 and vocab_size >= 2, got {max_tokens}, {vocab_size}"
        )
    ids = torch.zeros(len(texts), max_tokens, dtype=torch.int64)
    for row, text in enumerate(texts):
        words = _WORD.findall(text.lower())[:max_tokens]
        for column, word in enumerate(words):
            ids[row, column] = 1 + zlib.crc32(word.encode()) % (vocab_size - 1)
    return ids


class LearnedLanguageEncoder(nn.Module):
    """Token + learned position embeddings, one pre-norm self-attention layer, final LayerNorm.

    ``forward(texts) -> (B, max_tokens, width)``. Padding slots are masked as attention keys (the
    first slot always stays visible, so an empty text is still defined); their outputs are kept,
    like CLIP's 77 outputs, so the sequence length is fixed.
    """

    def __init__(
        self,
        width: int,
        *,
        max_tokens: int = 77,
        vocab_size: int = 4096,
        n_heads: int = 4,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        self.width, self.max_tokens, self.vocab_size = width, max_tokens, vocab_size
        self.token_embedding = nn.Embedding(vocab_size, width)
        self.position_embedding = nn.Parameter(torch.randn(max_tokens, width) * 0.02)
        self.layer = PreNormLayer(width, n_heads, 4 * width, dropout)
        self.norm = nn.LayerNorm(width)

    def forward(self, texts: Sequence[str]) -> Tensor:
        ids = tokenize(texts, self.max_tokens, self.vocab_size).to(self.position_embedding.device)
        padding = ids == 0
        padding[:, 0] = False
        tokens = self.token_embedding(ids) + self.position_embedding
        return self.norm(self.layer(tokens, key_padding_mask=padding))


class CLIPLanguageEncoder(nn.Module):
    """Frozen CLIP (RN50) text transformer: ``forward(texts) -> (B, 77, 512)`` after ``ln_final``.

    Needs OpenAI's ``clip`` package and a local weights file (nothing is downloaded). The text
    parts are kept as frozen parameters, so they are saved with the policy's state dict.
    """

    width = CLIP_WIDTH
    max_tokens = CLIP_TOKENS

    def __init__(self, weights: str | os.PathLike) -> None:
        super().__init__()
        path = Path(weights)
        if not path.is_file():
            raise ValueError(f"{path}: CLIP weights file not found")
        try:
            import clip
        except ImportError:
            raise ValueError(
                "language encoder 'clip': needs OpenAI's clip package "
                "(pip install git+https://github.com/openai/CLIP.git) and a local RN50 weights file; "
                "use the learned encoder otherwise"
            ) from None
        model, _ = clip.load(str(path), device="cpu", jit=False)
        self._tokenize = clip.tokenize
        self.token_embedding = model.token_embedding
        self.positional_embedding = model.positional_embedding
        self.transformer = model.transformer
        self.ln_final = model.ln_final
        self.requires_grad_(False)

    @torch.no_grad()
    def forward(self, texts: Sequence[str]) -> Tensor:
        device = self.positional_embedding.device
        ids = self._tokenize(list(texts), truncate=True).to(device)
        tokens = self.token_embedding(ids) + self.positional_embedding
        tokens = self.transformer(tokens.permute(1, 0, 2)).permute(1, 0, 2)
        return self.ln_final(tokens)


def build_language_encoder(kind: str, width: int, max_tokens: int, clip_weights: str | None) -> nn.Module:
    """The language encoder by kind (:data:`LANGUAGE_ENCODERS`); CLIP fixes width 512 and 77 tokens."""
    if kind == "learned":
        return LearnedLanguageEncoder(width, max_tokens=max_tokens)
    if kind == "clip":
        if clip_weights is None:
            raise ValueError("language encoder 'clip': needs clip_weights, a local RN50 weights file")
        if (width, max_tokens) != (CLIP_WIDTH, CLIP_TOKENS):
            raise ValueError(
                f"language encoder 'clip': gives {CLIP_TOKENS} x {CLIP_WIDTH} tokens, "
                f"got max_tokens={max_tokens}, width={width}"
            )
        return CLIPLanguageEncoder(clip_weights)
    raise ValueError(f"unknown language encoder {kind!r}; allowed: {list(LANGUAGE_ENCODERS)}")
