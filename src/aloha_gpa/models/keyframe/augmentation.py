"""RVT-2's SE(3) augmentation of keyframe samples (``apply_se3_aug_con``), batched torch on any device.

Per sample, the cloud and the target gripper pose move as one rigid body: a yaw ``R`` about the
world z axis through the keyframe position ``t``, then a translation ``Δ``:
``p' = R (p - t) + t + Δ``, ``t' = t + Δ``, ``R_act' = R · R_act``. The gripper pose seen from the
cloud is therefore unchanged; only where the scene sits in the workspace changes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch


def yaw_matrix(angle: torch.Tensor) -> torch.Tensor:
    """Rotations by ``angle`` (B,) radians about the z axis: (B, 3, 3), acting on column vectors."""
    cos, sin = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(angle), torch.ones_like(angle)
    rows = (cos, -sin, zero), (sin, cos, zero), (zero, zero, one)
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a ⊗ b`` of wxyz quaternions (..., 4): the rotation ``b`` then ``a``."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def se3_augment(
    points: torch.Tensor,
    position: torch.Tensor,
    quaternion: torch.Tensor,
    *,
    bounds: Sequence[float],
    translation: float = 0.125,
    yaw_deg: float = 45.0,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Randomly yaw and shift a batch of clouds with their target poses (the module docstring).

    Per sample ``Δ ~ U(±translation * extent)`` per axis of the ``bounds`` box, clamped so that
    ``position + Δ`` stays inside it, and ``yaw ~ U(±yaw_deg)`` degrees, continuous.

    Args:
        points: (B, N, 3) clouds; padding points are moved too (the caller's mask still applies).
        position: (B, 3) target keyframe positions.
        quaternion: (B, 4) target keyframe rotations, wxyz.
        bounds: the workspace box ``(x0, y0, z0, x1, y1, z1)``.
        translation: shift range as a fraction of the box's extent per axis.
        yaw_deg: yaw range in degrees.
        generator: the random source (default: torch's global one, which the trainer restores on
            resume); the draws happen on its device and move to the points' device.

    Returns:
        ``(points, position, quaternion)`` transformed; quaternions with w >= 0.
    """
    batch = points.shape[0]
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
    if position.shape != (batch, 3):
        raise ValueError(f"position: expected shape ({batch}, 3), got {tuple(position.shape)}")
    if quaternion.shape != (batch, 4):
        raise ValueError(f"quaternion: expected shape ({batch}, 4), got {tuple(quaternion.shape)}")
    if len(bounds) != 6:
        raise ValueError(f"bounds: expected (x0, y0, z0, x1, y1, z1), got {bounds}")
    if translation < 0 or yaw_deg < 0:
        raise ValueError(f"translation and yaw_deg: expected >= 0, got {translation} and {yaw_deg}")
    device, dtype = points.device, points.dtype
    source = device if generator is None else generator.device
    draws = torch.rand((batch, 4), generator=generator, device=source, dtype=dtype).to(device)
    low = torch.tensor(bounds[:3], device=device, dtype=dtype)
    high = torch.tensor(bounds[3:], device=device, dtype=dtype)
    shift = (2 * draws[:, :3] - 1) * translation * (high - low)
    shifted = torch.minimum(torch.maximum(position + shift, low), high)
    angle = (2 * draws[:, 3] - 1) * math.radians(yaw_deg)
    rotation = yaw_matrix(angle)
    centre = position[:, None, :]
    points = (points - centre) @ rotation.transpose(1, 2) + shifted[:, None, :]
    half = angle / 2
    zero = torch.zeros_like(half)
    quaternion = quaternion_multiply(torch.stack([half.cos(), zero, zero, half.sin()], dim=-1), quaternion)
    quaternion = torch.where(quaternion[:, :1] < 0, -quaternion, quaternion)
    return points, shifted, quaternion


__all__ = ["quaternion_multiply", "se3_augment", "yaw_matrix"]
