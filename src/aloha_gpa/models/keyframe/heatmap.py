"""Translation heatmaps over the virtual views: RVT's soft labels, their loss, and the 3-D decode.

Heatmaps are (B, V, H, W) with H = W = the render resolution and (row, col) as in
``render.project_to_pixels``. The decode scores every point of a res^3 grid of pixel-centre
points by the mean of the views' probabilities at its projections (RVT
``get_max_3d_frm_hm_cube``); for axis-aligned views that score factorises into per-view planes,
so no 3-D index tables are needed (research note f.6).
"""

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from aloha_gpa.models.keyframe.render import VIEWS, View, pixel_centres, project_to_pixels, view_frames


def gaussian_heatmaps(pixels: Tensor, resolution: int, sigma: float = 1.5) -> Tensor:
    """Soft labels (B, V, H, W) from continuous (row, col) pixels (B, V, 2) (RVT ``generate_hm_from_pt``).

    An unnormalised Gaussian, zeroed below exp(-4.5) (beyond 3 sigma), normalised to sum 1 per view.
    A label with no pixel within 3 sigma stays all zero (it then adds nothing to the loss).
    """
    line = torch.arange(resolution, device=pixels.device, dtype=pixels.dtype)
    rows = (line - pixels[..., 0, None]) ** 2  # (B, V, H)
    cols = (line - pixels[..., 1, None]) ** 2  # (B, V, W)
    squared = rows[..., :, None] + cols[..., None, :]
    heat = torch.exp(-squared / (2 * sigma**2))
    heat = torch.where(heat < math.exp(-4.5), torch.zeros_like(heat), heat)
    return heat / heat.sum(dim=(-2, -1), keepdim=True).clamp_min(1e-12)


def soft_labels(points: Tensor, resolution: int, sigma: float = 1.5) -> Tensor:
    """RVT's soft labels (B, V, R, R) of cube-frame points (B, 3) in the virtual views."""
    return gaussian_heatmaps(project_to_pixels(points[:, None], resolution)[:, 0], resolution, sigma)


def heatmap_loss(logits: Tensor, targets: Tensor, reduction: str = "mean") -> Tensor:
    """Cross entropy with probability targets over the H*W pixel classes of each view (B, V, H, W),
    averaged over the views; ``reduction="mean"`` also over the batch, ``"none"`` gives (B,)."""
    per_view = F.cross_entropy(
        logits.flatten(2).flatten(0, 1), targets.flatten(2).flatten(0, 1), reduction="none"
    )
    per_sample = per_view.view(logits.shape[:2]).mean(dim=1)
    return per_sample.mean() if reduction == "mean" else per_sample


def _view_axes(views: tuple[View, ...]) -> list[tuple[int, int, int, int]]:
    """Per view (column axis, column sign, row axis, row sign); the views must be axis-aligned."""
    rotations, _ = view_frames(views)
    axes = []
    for rotation in rotations:
        signed = []
        for vector in rotation[:2]:  # right (columns), down (rows)
            axis = int(vector.abs().argmax())
            if not torch.allclose(vector.abs(), torch.eye(3, dtype=vector.dtype)[axis], atol=1e-9):
                raise ValueError("the factorised decode needs axis-aligned views")
            signed += [axis, int(torch.sign(vector[axis]))]
        axes.append(tuple(signed))
    return axes


def grid_scores(heatmap_logits: Tensor, views: tuple[View, ...] = VIEWS) -> Tensor:
    """S[b, i, j, k] (B, res, res, res): mean view probability at grid point (x_i, y_j, z_k).

    Grid coordinate x_i = ``pixel_centres(res)[i]`` projects exactly onto a pixel centre, so each
    view contributes its probability plane, flipped and transposed onto its two axes and broadcast
    along the third.
    """
    probabilities = heatmap_logits.flatten(2).softmax(-1).view_as(heatmap_logits)
    total = heatmap_logits.new_zeros(())
    for v, (col_axis, col_sign, row_axis, row_sign) in enumerate(_view_axes(views)):
        plane = probabilities[:, v]  # (B, row, col)
        if row_sign < 0:
            plane = plane.flip(-2)
        if col_sign < 0:
            plane = plane.flip(-1)
        if row_axis > col_axis:
            plane = plane.transpose(-2, -1)  # dims now ordered by ascending axis
        missing = 3 - row_axis - col_axis
        total = total + plane.unsqueeze(1 + missing)
    return total / len(views)


def decode(heatmap_logits: Tensor, views: tuple[View, ...] = VIEWS) -> Tensor:
    """The cube point (B, 3) maximising the factorised multi-view score over the res^3 grid."""
    resolution = heatmap_logits.shape[-1]
    scores = grid_scores(heatmap_logits, views)
    best = scores.flatten(1).argmax(-1)
    i = best // resolution**2
    j = (best // resolution) % resolution
    k = best % resolution
    centres = pixel_centres(resolution, heatmap_logits.device).to(heatmap_logits.dtype)
    return torch.stack([centres[i], centres[j], centres[k]], dim=-1)


def bilinear_sample(images: Tensor, pixels: Tensor) -> Tensor:
    """Bilinearly interpolate images (B, H, W) at continuous (row, col) pixels (B, N, 2); 0 outside."""
    batch, height, width = images.shape
    base = torch.floor(pixels)
    frac = pixels - base
    base = base.long()
    values = images.new_zeros(pixels.shape[:2])
    flat = images.flatten(1)
    for dr in (0, 1):
        for dc in (0, 1):
            row, col = base[..., 0] + dr, base[..., 1] + dc
            weight = (frac[..., 0] if dr else 1 - frac[..., 0]) * (frac[..., 1] if dc else 1 - frac[..., 1])
            inside = (row >= 0) & (row < height) & (col >= 0) & (col < width)
            index = (row.clamp(0, height - 1) * width + col.clamp(0, width - 1)).view(batch, -1)
            values = values + torch.where(inside, weight * flat.gather(1, index), 0.0)
    return values


def brute_force_scores(heatmap_logits: Tensor, views: tuple[View, ...] = VIEWS) -> tuple[Tensor, Tensor]:
    """Reference scores (B, res^3) and grid points (res^3, 3): project every grid point, interpolate."""
    batch, count, resolution = heatmap_logits.shape[:2] + heatmap_logits.shape[-1:]
    probabilities = heatmap_logits.flatten(2).softmax(-1).view_as(heatmap_logits)
    centres = pixel_centres(resolution, heatmap_logits.device).to(heatmap_logits.dtype)
    grid = torch.cartesian_prod(centres, centres, centres)  # x slowest, z fastest
    pixels = project_to_pixels(grid[None].expand(batch, -1, -1), resolution, views)  # (B, G, V, 2)
    scores = sum(bilinear_sample(probabilities[:, v], pixels[:, :, v]) for v in range(count))
    return scores / count, grid


def decode_brute_force(heatmap_logits: Tensor, views: tuple[View, ...] = VIEWS) -> Tensor:
    """RVT's decode done literally (small resolutions only): the argmax grid point (B, 3)."""
    scores, grid = brute_force_scores(heatmap_logits, views)
    return grid[scores.argmax(-1)]
