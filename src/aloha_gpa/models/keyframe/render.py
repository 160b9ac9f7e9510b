"""RVT-2-style virtual views: a point cloud placed in the unit cube, rendered orthographically.

Pure torch and batched, so it runs on CPU in tests and unchanged on CUDA (RVT's renderer is
CUDA-only). Scene bounds are arguments; nothing here knows about a scene.

View geometry. Each view is a look-at camera at ``eye`` looking at the origin with ``up``. Its
camera axes are ``forward = -eye/|eye|``, ``right = forward x up`` (normalised) and
``down = forward x right``; a cube point ``p`` has ``s_col = p.right``, ``s_row = p.down`` (both in
[-1, 1] inside the frustum) and depth ``(p - eye).forward`` (no near plane, so the eye only offsets
depth). Pixel ``j`` of ``resolution`` spans ``[-1 + 2j/res, -1 + 2(j+1)/res]``, so its centre is
``-1 + (2j+1)/res`` and the continuous coordinate of ``s`` is ``(s + 1) * res / 2 - 0.5``.
For the three views this gives (derived from the matrices; see ``view_frames``):

- top   (eye (0,0,1),   up (0,1,0)): column = +x, row = -y, depth = 1 - z;
- front (eye (1,0,0),   up (0,0,1)): column = +y, row = -z, depth = 1 - x;
- right (eye (0,0.5,0), up (0,0,1)): column = -x, row = -z, depth = 0.5 - y.

Rows grow downwards in the image (image up = the view's up vector). RVT's PyTorch3D-style screen
may mirror columns; a model trained from scratch only needs one consistent convention.
"""

from dataclasses import dataclass

import torch
from torch import Tensor

from aloha_gpa.geometry import SCENE_BOUNDS

RESOLUTION = 224
"""RVT-2's rendered image size per view."""


@dataclass(frozen=True)
class View:
    """An orthographic look-at camera aimed at the origin of the cube."""

    name: str
    eye: tuple[float, float, float]
    up: tuple[float, float, float]


VIEWS: tuple[View, ...] = (
    View("top", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    View("front", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    View("right", (0.0, 0.5, 0.0), (0.0, 0.0, 1.0)),
)
"""RVT-2's three views (``three_views``), in its order."""


def view_frames(views: tuple[View, ...] = VIEWS) -> tuple[Tensor, Tensor]:
    """Rotations (V, 3, 3) with rows (right, down, forward) and eyes (V, 3) of the look-at cameras."""
    eyes = torch.tensor([view.eye for view in views], dtype=torch.float64)
    ups = torch.tensor([view.up for view in views], dtype=torch.float64)
    forward = -eyes / eyes.norm(dim=-1, keepdim=True)
    right = torch.linalg.cross(forward, ups)
    right = right / right.norm(dim=-1, keepdim=True)
    down = torch.linalg.cross(forward, right)
    return torch.stack([right, down, forward], dim=1), eyes


def place_in_cube(
    points: Tensor, bounds: tuple[float, ...] = SCENE_BOUNDS
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Crop world points (B, N, 3) to ``bounds`` and map them to [-1, 1]^3 (RVT ``place_pc_in_cube``).

    Returns the cube points (dropped ones set to 0 so later arithmetic stays finite), the validity
    mask (B, N) (finite and inside the bounds, inclusive), and ``centre`` (3,) and ``scale`` () for
    ``points_to_world``. Centre = the bounds' middle; scale = 2 / the largest extent.
    """
    low = torch.tensor(bounds[:3], dtype=points.dtype, device=points.device)
    high = torch.tensor(bounds[3:], dtype=points.dtype, device=points.device)
    mask = torch.isfinite(points).all(-1) & ((points >= low) & (points <= high)).all(-1)
    centre = (low + high) / 2
    scale = 2 / (high - low).max()
    cube = torch.where(mask[..., None], (points - centre) * scale, torch.zeros_like(points))
    return cube, mask, centre, scale


def points_to_world(points: Tensor, centre: Tensor, scale: Tensor | float) -> Tensor:
    """Invert ``place_in_cube``: cube points (..., 3) back to world metres."""
    return points / scale + centre


def zoom(points: Tensor, centre: Tensor, factor: float = 4.0) -> Tensor:
    """The fine stage's cube: ``factor * (p - centre)`` for points (B, N, 3) and centres (B, 3) (a.5)."""
    return factor * (points - centre[:, None, :])


def unzoom(points: Tensor, centre: Tensor, factor: float = 4.0) -> Tensor:
    """Invert ``zoom``: fine-stage points (B, N, 3) back to the coarse cube."""
    return points / factor + centre[:, None, :]


def _camera_coordinates(points: Tensor, views: tuple[View, ...]) -> Tensor:
    """(B, N, V, 3): each point's (s_col, s_row, depth) in every view."""
    rotations, eyes = view_frames(views)
    rotations = rotations.to(points)
    eyes = eyes.to(points)
    offsets = points[:, :, None, :] - eyes  # (B, N, V, 3)
    return torch.einsum("bnvk,vjk->bnvj", offsets, rotations)


def project_to_pixels(
    points: Tensor, resolution: int = RESOLUTION, views: tuple[View, ...] = VIEWS
) -> Tensor:
    """Continuous (row, col) pixel coordinates (B, N, V, 2) of cube points; pixel centres are integers."""
    camera = _camera_coordinates(points, views)
    screen = camera[..., [1, 0]]  # (s_row, s_col)
    return (screen + 1) * resolution / 2 - 0.5


def pixel_centres(resolution: int, device: torch.device | None = None) -> Tensor:
    """The cube coordinates (resolution,) of the pixel centres: linspace(-1 + 1/res, 1 - 1/res)."""
    return torch.linspace(-1 + 1 / resolution, 1 - 1 / resolution, resolution, device=device)


def normalised_xyz(points: Tensor, mask: Tensor) -> Tensor:
    """RVT's ``norm_corr``: xyz / max|xyz| per sample over its valid points (B, N, 3)."""
    magnitude = torch.where(mask[..., None], points.abs(), torch.zeros_like(points)).amax(dim=(1, 2))
    return points / magnitude.clamp_min(1e-12)[:, None, None]


def _splat_entries(
    points: Tensor, mask: Tensor, resolution: int, views: tuple[View, ...], radius: int
) -> tuple[Tensor, Tensor, Tensor]:
    """Flat pixel index, depth and point index of every (point, view, splat offset), flattened.

    An entry that lands outside its image (or belongs to a masked point) gets the spare pixel
    index ``B * V * res * res``, one past the images, instead of being dropped, and the indices
    are built from a row part and a column part in int32 (int64 past its range): boolean
    indexing and int64 (row, col) pairs of the (B, N, V, K) entries made this most of a keyframe
    training step's time.
    """
    batch, count = points.shape[:2]
    spare = batch * len(views) * resolution * resolution
    kind = torch.int32 if max(spare, batch * count) < torch.iinfo(torch.int32).max else torch.int64
    camera = _camera_coordinates(points, views)  # (B, N, V, 3)
    hit = torch.floor((camera[..., :2] + 1) * resolution / 2).to(kind)  # (col, row) of the hit
    steps = torch.arange(-radius, radius + 1, dtype=kind, device=points.device)
    col, row = hit[..., 0, None] + steps, hit[..., 1, None] + steps  # (B, N, V, 2r + 1) each
    inside = ((col >= 0) & (col < resolution))[..., :, None] & ((row >= 0) & (row < resolution))[..., None, :]
    inside &= mask[:, :, None, None, None]
    image = torch.arange(batch * len(views), dtype=kind, device=points.device).view(batch, 1, -1)
    start = (image * (resolution * resolution))[..., None, None]  # (B, 1, V, 1, 1)
    flat = start + col[..., :, None] + (row * resolution)[..., None, :]  # (B, N, V, 2r + 1, 2r + 1)
    flat = torch.where(inside, flat, spare)
    depth = camera[..., 2, None, None].expand(flat.shape)
    index = torch.arange(batch * count, dtype=kind, device=points.device).view(batch, count, 1, 1, 1)
    return flat.flatten().long(), depth.flatten(), index.expand(flat.shape).flatten()


def _zbuffer(flat: Tensor, depth: Tensor, index: Tensor, size: int) -> tuple[Tensor, Tensor]:
    """Per pixel the nearest depth (inf if empty) and the winning point (lowest index among ties, -1);
    entries at the spare pixel ``size`` are ignored."""
    nearest = torch.full((size + 1,), torch.inf, dtype=depth.dtype, device=depth.device)
    nearest = nearest.scatter_reduce(0, flat, depth, reduce="amin")
    sentinel = torch.iinfo(index.dtype).max
    candidates = torch.where(depth == nearest[flat], index, sentinel)  # only the nearest compete
    winner = torch.full((size + 1,), sentinel, dtype=index.dtype, device=depth.device)
    winner = winner.scatter_reduce(0, flat, candidates, reduce="amin")[:size].long()
    return nearest[:size], torch.where(winner == sentinel, -1, winner)


def pixel_location_channels(
    batch: int, views: int, resolution: int, device: torch.device | None = None
) -> Tensor:
    """RVT's ``pixel_loc`` (B, V, 3, H, W): view index, row and column, each linspace(-1, 1)."""
    view = torch.linspace(-1, 1, views, device=device)[:, None, None].expand(views, resolution, resolution)
    line = torch.linspace(-1, 1, resolution, device=device)
    row = line[None, :, None].expand(views, resolution, resolution)
    col = line[None, None, :].expand(views, resolution, resolution)
    return torch.stack([view, row, col], dim=1)[None].expand(batch, -1, -1, -1, -1)


def render_views(
    points: Tensor,
    features: Tensor,
    mask: Tensor,
    resolution: int = RESOLUTION,
    splat_radius_px: int = 2,
    views: tuple[View, ...] = VIEWS,
) -> Tensor:
    """Render cube points (B, N, 3) with features (B, N, F) (RGB) into (B, V, 3 + F + 1 + 3, H, W).

    A scatter z-buffer: every valid point splats into the (2r+1)^2 pixels around its own, and per
    pixel the point nearest the eye wins (equivalent to a z-buffer followed by a nearest-wins
    dilation). Channels: [xyz / max|xyz| (3), features (F), depth (1), pixel location (3)]; empty
    pixels have features 0 and depth -1; depth is mean-subtracted over each image's valid pixels.
    """
    batch = points.shape[0]
    size = batch * len(views) * resolution * resolution
    flat, depth, index = _splat_entries(points, mask, resolution, views, splat_radius_px)
    nearest, winner = _zbuffer(flat, depth, index, size)
    valid = winner >= 0
    per_point = torch.cat([normalised_xyz(points, mask), features.to(points.dtype)], dim=-1).flatten(0, 1)
    image = torch.where(valid[:, None], per_point[winner.clamp_min(0)], torch.zeros_like(per_point[:1]))
    image = image.view(batch, len(views), resolution, resolution, -1).permute(0, 1, 4, 2, 3)
    valid = valid.view(batch, len(views), 1, resolution, resolution)
    raw = torch.where(valid, nearest.view_as(valid), torch.zeros_like(valid, dtype=points.dtype))
    mean = raw.sum(dim=(2, 3, 4), keepdim=True) / valid.sum(dim=(2, 3, 4), keepdim=True).clamp_min(1)
    depth_image = torch.where(valid, raw - mean, torch.full_like(raw, -1.0))
    location = pixel_location_channels(batch, len(views), resolution, points.device).to(points.dtype)
    return torch.cat([image, depth_image, location], dim=2)
