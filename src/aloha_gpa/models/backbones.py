"""Image tokens for the policies: a ResNet18 trunk, a 1x1 projection and 2-D sine positions.

As in ACT (and DETR): torchvision's ResNet18 up to ``layer4`` (stride 32, so a 480x640 image
gives 15x20 = 300 tokens), optionally with frozen BatchNorm and weights from a local file (nothing
is downloaded), a 1x1 convolution to the model width, and DETR's normalised sine position
embedding. All cameras share the trunk; their tokens are concatenated view-major, row-major.
"""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import torch
import torchvision
from einops import rearrange
from safetensors.torch import load_file
from torch import nn
from torchvision.ops.misc import FrozenBatchNorm2d

from aloha_gpa.models.batchnorm_folding import FoldedCopy

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
TRUNK_CHANNELS = 512
"""Channels of ResNet18's ``layer4``."""
TRUNK_STRIDE = 32


def load_trunk_weights(trunk: nn.Module, path: str | os.PathLike) -> None:
    """Load a torchvision ResNet18 state dict (``.safetensors``, or ``.pth`` read weights-only).

    Keys of the classifier (``fc.*``) are ignored; any other missing or unexpected key is an error.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: backbone weights file not found")
    try:
        if path.suffix == ".safetensors":
            state = load_file(path)
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise ValueError(f"{path}: not a readable weights file ({type(error).__name__}: {error})") from None
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    missing, unexpected = trunk.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.startswith("fc.") and not k.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise ValueError(
            f"{path}: not a ResNet18 state dict (missing {missing[:3]}, unexpected {unexpected[:3]})"
        )


class ResNetTrunk(nn.Module):
    """ResNet18 up to ``layer4``: (N, 3, H, W) float -> (N, 512, H/32, W/32).

    Args:
        frozen_batchnorm: use torchvision's ``FrozenBatchNorm2d`` (fixed statistics, no affine
            training), as ACT does with pretrained weights.
        weights: optional local ResNet18 weights file (ImageNet weights cannot be downloaded here).
    """

    own_inference_weights = True
    """Inference runs through the folded copy (``Bf16Weights`` leaves the trunk alone)."""

    def __init__(self, *, frozen_batchnorm: bool = False, weights: str | os.PathLike | None = None) -> None:
        super().__init__()
        norm_layer = FrozenBatchNorm2d if frozen_batchnorm else nn.BatchNorm2d
        resnet = torchvision.models.resnet18(weights=None, norm_layer=norm_layer)
        if weights is not None:
            load_trunk_weights(resnet, weights)
        self.body = nn.Sequential(*list(resnet.children())[:-2])  # drop avgpool and fc
        # channels_last: oneDNN's fast convolutions (bf16 inference on AMX ran 2x faster).
        self.body.to(memory_format=torch.channels_last)
        self._inference_body = FoldedCopy(self.body)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Training, or anything that needs gradients, runs the network itself; inference (eval
        mode, no grad) its BatchNorm-folded copy, kept in bf16 under bf16 autocast; under
        ``torch.compile`` the network itself, whose BatchNorms inductor's freezing folds."""
        images = images.contiguous(memory_format=torch.channels_last)
        if self.training or torch.is_grad_enabled() or torch.compiler.is_compiling():
            return self.body(images)
        device = images.device.type
        bf16 = torch.is_autocast_enabled(device) and torch.get_autocast_dtype(device) == torch.bfloat16
        return self._inference_body.get(torch.bfloat16 if bf16 else torch.float32)(images)


def sine_position_embedding(height: int, width: int, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """DETR's normalised 2-D sine embedding: (dim, height, width), half for y, half for x."""
    if dim % 4:
        raise ValueError(f"dim: expected a multiple of 4 for the 2-D sine embedding, got {dim}")
    features = dim // 2
    scale, eps = 2 * math.pi, 1e-6
    y = torch.arange(1, height + 1, dtype=torch.float32)[:, None].expand(height, width)
    x = torch.arange(1, width + 1, dtype=torch.float32)[None, :].expand(height, width)
    y = y / (height + eps) * scale
    x = x / (width + eps) * scale
    frequencies = temperature ** (2 * (torch.arange(features) // 2) / features)
    pos_x = x[..., None] / frequencies
    pos_y = y[..., None] / frequencies
    pos_x = torch.stack([pos_x[..., 0::2].sin(), pos_x[..., 1::2].cos()], dim=-1).flatten(-2)
    pos_y = torch.stack([pos_y[..., 0::2].sin(), pos_y[..., 1::2].cos()], dim=-1).flatten(-2)
    return rearrange(torch.cat([pos_y, pos_x], dim=-1), "h w d -> d h w")


@functools.lru_cache(maxsize=16)
def _token_positions(height: int, width: int, dim: int) -> torch.Tensor:
    """The sine embedding as (h * w, dim) rows, computed once per grid (read-only: callers copy;
    a normal tensor even when first asked for under ``inference_mode``, so training can use it)."""
    with torch.inference_mode(False):
        return rearrange(sine_position_embedding(height, width, dim), "d h w -> (h w) d").contiguous()


class ImageNormalize(nn.Module):
    """(N, 3, H, W) uint8 (0..255) or float (0..1) -> ImageNet-normalised float.

    One fused multiply-add per pixel, ``x * scale + shift`` (for uint8 ``scale`` takes the 1/255
    in), instead of three passes over the frame; equal to ``(x / 255 - mean) / std`` up to float
    rounding."""

    def __init__(self) -> None:
        super().__init__()
        mean, std = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
        self.register_buffer("scale", 1.0 / std, persistent=False)
        self.register_buffer("uint8_scale", 1.0 / (255.0 * std), persistent=False)
        self.register_buffer("shift", -mean / std, persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        scale = self.uint8_scale if images.dtype == torch.uint8 else self.scale
        return torch.addcmul(self.shift, images.float(), scale)


class ImageTokenizer(nn.Module):
    """Camera images -> tokens and their position embeddings.

    ``forward(images)`` takes (batch, n_cameras, 3, H, W), uint8 (0..255) or float (0..1), and
    returns ``tokens`` (batch, n_cameras * h * w, d_model) and ``pos`` (n_cameras * h * w, d_model)
    with h = H/32, w = W/32; every camera gets the same position grid.
    """

    def __init__(
        self,
        d_model: int,
        *,
        frozen_batchnorm: bool = False,
        weights: str | os.PathLike | None = None,
    ) -> None:
        super().__init__()
        self.trunk = ResNetTrunk(frozen_batchnorm=frozen_batchnorm, weights=weights)
        self.project = nn.Conv2d(TRUNK_CHANNELS, d_model, kernel_size=1)
        self.d_model = d_model
        self.normalize = ImageNormalize()

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if images.dim() != 5 or images.shape[2] != 3:
            raise ValueError(f"images: expected (batch, n_cameras, 3, H, W), got {tuple(images.shape)}")
        batch, cameras = images.shape[:2]
        features = self.project(self.trunk(self.normalize(images.flatten(0, 1))))  # (b*c, d, h, w)
        height, width = features.shape[-2:]
        tokens = rearrange(features, "(b c) d h w -> b (c h w) d", b=batch, c=cameras)
        # Under torch.compile the rows are computed in the graph (a constant there); dynamo does
        # not trace through lru_cache.
        positions = _token_positions.__wrapped__ if torch.compiler.is_compiling() else _token_positions
        pos = positions(height, width, self.d_model).to(features.device).repeat(cameras, 1)
        return tokens, pos.to(tokens.dtype)
