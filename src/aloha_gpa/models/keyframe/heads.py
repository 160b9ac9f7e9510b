"""Output heads of a stage: convex heatmap upsampling, waypoint features, rotation/gripper logits.

Follows RVT-2 (research note a.4, items 6-8): the translation heatmap is a coarse token map
upsampled by learned convex combinations (RAFT), and rotation is three autoregressive bin
classifiers, each conditioned on the bins before it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from aloha_gpa.models.transformer import sinusoid_table


class ConvexUpsample(nn.Module):
    """Upsample a token map r times by convex combinations of each coarse pixel's k x k neighbours.

    A conv net predicts the coarse map (``out_dim`` channels); another predicts, per coarse pixel,
    r^2 sets of k^2 weights (scaled by ``mask_scale``, softmaxed over the neighbours). The coarse
    map is padded by replication, so a constant map upsamples to the same constant everywhere
    (RAFT pads with zeros, which darkens the border).
    """

    def __init__(
        self, in_dim: int, out_dim: int, up_ratio: int, kernel: int = 3, mask_scale: float = 0.1
    ) -> None:
        super().__init__()
        if kernel % 2 == 0:
            raise ValueError(f"ConvexUpsample: kernel must be odd, got {kernel}")
        self.out_dim, self.up_ratio, self.kernel, self.mask_scale = out_dim, up_ratio, kernel, mask_scale
        hidden = 2 * in_dim
        self.coarse = nn.Sequential(
            nn.Conv2d(in_dim, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, out_dim, 3, padding=1),
        )
        self.mask = nn.Sequential(
            nn.Conv2d(in_dim, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, up_ratio**2 * kernel**2, 1),
        )

    def forward(self, x: Tensor) -> Tensor:
        """(N, in_dim, h, w) -> (N, out_dim, h * r, w * r)."""
        n, _, h, w = x.shape
        r, k = self.up_ratio, self.kernel
        mask = (self.mask_scale * self.mask(x)).view(n, 1, k * k, r, r, h, w).softmax(dim=2)
        coarse = F.pad(self.coarse(x), (k // 2,) * 4, mode="replicate")
        neighbours = F.unfold(coarse, k).view(n, self.out_dim, k * k, 1, 1, h, w)
        fine = (mask * neighbours).sum(dim=2)  # (N, out, r, r, h, w)
        return fine.permute(0, 1, 4, 2, 5, 3).reshape(n, self.out_dim, h * r, w * r)


def sample_features(feature_maps: Tensor, pixels: Tensor, patch_size: int) -> Tensor:
    """Bilinearly sample token maps (B, V, C, h, w) at rendered-image pixels (B, V, 2) -> (B, V, C).

    ``pixels`` are continuous (row, col) in the rendered image (pixel centres are integers, the
    image is ``h * patch_size`` wide); token coordinate = (pixel + 0.5) / patch_size - 0.5, so a
    token's centre is the centre of its patch. Coordinates are clamped to the grid's border.
    """
    batch, views, channels, h, w = feature_maps.shape
    coordinates = (pixels + 0.5) / patch_size - 0.5
    row = coordinates[..., 0].clamp(0, h - 1)
    col = coordinates[..., 1].clamp(0, w - 1)
    row0, col0 = row.floor().long(), col.floor().long()
    row_frac, col_frac = row - row0, col - col0
    flat = feature_maps.flatten(3)  # (B, V, C, h*w)
    sampled = feature_maps.new_zeros(batch, views, channels)
    for row_index, row_weight in ((row0, 1 - row_frac), ((row0 + 1).clamp(max=h - 1), row_frac)):
        for col_index, col_weight in ((col0, 1 - col_frac), ((col0 + 1).clamp(max=w - 1), col_frac)):
            index = (row_index * w + col_index)[..., None, None].expand(-1, -1, channels, 1)
            sampled = sampled + (row_weight * col_weight)[..., None] * flat.gather(3, index)[..., 0]
    return sampled


def noisy_bins(bins: Tensor, max_shift: int, n_bins: int, generator: torch.Generator | None = None) -> Tensor:
    """Teacher-forcing bins with a uniform shift in [-max_shift, max_shift] per entry, modulo n_bins.

    RVT-2's ``rot_x_y_aug = 2``; the range here is symmetric (inclusive on both ends).
    """
    shift = torch.randint(
        -max_shift, max_shift + 1, bins.shape, generator=generator, device=bins.device, dtype=bins.dtype
    )
    return (bins + shift) % n_bins


def _mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """RVT's head MLP: Linear -> ReLU -> Linear (hidden // 2) -> ReLU -> Linear."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden // 2),
        nn.ReLU(),
        nn.Linear(hidden // 2, out_dim),
    )


def autoregressive_rotation(
    f: Tensor, embedding: Tensor, heads: tuple[nn.Module, nn.Module, nn.Module], teacher_bins: Tensor | None
) -> Tensor:
    """Rotation logits (B, 3, n_bins): x, then y given x, then z given x and y (RVT ``rot_ver 1``).

    Earlier bins condition later ones through ``embedding`` (a fixed sinusoidal table, one row
    per bin) added to the features ``f``: the teacher bins when given (training), otherwise the
    argmax of the logits just predicted.
    """
    head_x, head_y, head_z = heads
    x = head_x(f)
    bin_x = x.argmax(-1) if teacher_bins is None else teacher_bins[:, 0]
    f_x = f + embedding[bin_x]
    y = head_y(f_x)
    bin_y = y.argmax(-1) if teacher_bins is None else teacher_bins[:, 1]
    z = head_z(f_x + embedding[bin_y])
    return torch.stack([x, y, z], dim=1)


class ActionHeads(nn.Module):
    """Autoregressive rotation bins (:func:`autoregressive_rotation`) plus gripper / collision.

    ``forward(features (B, feature_dim), teacher_bins (B, 3) | None) -> dict`` with ``rotation``
    (B, 3, n_bins), ``gripper`` (B, 2) and ``collision`` (B, 2) logits. The rotation heads' input
    is normalised with LayerNorm instead of RVT's BatchNorm1d, so batch-1 inference and tiny
    batches behave exactly like training batches; gripper and collision read the features as they
    are, as in RVT.
    """

    def __init__(self, feature_dim: int, hidden: int = 256, n_bins: int = 72) -> None:
        super().__init__()
        self.n_bins = n_bins
        self.norm = nn.LayerNorm(feature_dim)
        self.register_buffer("bin_embedding", sinusoid_table(n_bins, feature_dim), persistent=False)
        self.rotation_x = _mlp(feature_dim, hidden, n_bins)
        self.rotation_y = _mlp(feature_dim, hidden, n_bins)
        self.rotation_z = _mlp(feature_dim, hidden, n_bins)
        self.gripper_collision = _mlp(feature_dim, hidden, 4)

    def forward(self, features: Tensor, teacher_bins: Tensor | None = None) -> dict[str, Tensor]:
        f = self.norm(features)
        heads = (self.rotation_x, self.rotation_y, self.rotation_z)
        rotation = autoregressive_rotation(f, self.bin_embedding, heads, teacher_bins)
        extra = self.gripper_collision(features)  # RVT's feat_fc_ex_rot reads the raw features
        return {"rotation": rotation, "gripper": extra[:, :2], "collision": extra[:, 2:]}


class GraspHeads(nn.Module):
    """The grasp detector's heads: autoregressive rotation bins and a grasp-pending logit pair.

    ``forward(features, teacher_bins) -> dict`` with ``rotation`` (B, 3, n_bins) and ``pending``
    (B, 2) logits (LayerNorm on the input, as :class:`ActionHeads`).
    """

    def __init__(self, feature_dim: int, hidden: int = 256, n_bins: int = 72) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(feature_dim)
        self.register_buffer("bin_embedding", sinusoid_table(n_bins, feature_dim), persistent=False)
        self.rotation_x = _mlp(feature_dim, hidden, n_bins)
        self.rotation_y = _mlp(feature_dim, hidden, n_bins)
        self.rotation_z = _mlp(feature_dim, hidden, n_bins)
        self.pending = _mlp(feature_dim, hidden, 2)

    def forward(self, features: Tensor, teacher_bins: Tensor | None = None) -> dict[str, Tensor]:
        f = self.norm(features)
        heads = (self.rotation_x, self.rotation_y, self.rotation_z)
        rotation = autoregressive_rotation(f, self.bin_embedding, heads, teacher_bins)
        return {"rotation": rotation, "pending": self.pending(f)}
