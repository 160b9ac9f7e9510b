"""Camera geometry of the Panda scene: intrinsics, camera-to-world extrinsics, depth -> points.

Conventions (OpenCV's, as RLBench's point clouds): the camera frame has +z along the optical
axis, +x right and +y down in the image, so a pixel (u, v) with metric z-depth ``d`` is the point
``d * K^-1 [u + 0.5, v + 0.5, 1]``. MuJoCo cameras look down their -z with +y up; the extrinsics
below fold that flip in, so ``world = R @ p_cam + t`` with ``[R | t]`` from :func:`extrinsics`.
"""

from __future__ import annotations

import mujoco
import numpy as np

FAR_FRACTION = 0.99
"""Depths beyond this fraction of the far clip plane are background (MuJoCo returns the far plane)."""
_FLIP = np.diag([1.0, -1.0, -1.0])
"""MuJoCo camera axes (x right, y up, looking down -z) -> OpenCV's (x right, y down, +z ahead)."""


def intrinsics(model: mujoco.MjModel, camera: str, image_size: tuple[int, int]) -> np.ndarray:
    """The 3x3 pinhole matrix of ``camera`` at ``image_size`` (height, width): f = (H/2)/tan(fovy/2)."""
    height, width = image_size
    fovy = np.deg2rad(model.camera(camera).fovy[0])
    focal = 0.5 * height / np.tan(0.5 * fovy)
    return np.array([[focal, 0.0, 0.5 * width], [0.0, focal, 0.5 * height], [0.0, 0.0, 1.0]])


def extrinsics(data: mujoco.MjData, camera: str) -> np.ndarray:
    """The 4x4 camera-to-world transform of ``camera`` (OpenCV axes) in the current state."""
    transform = np.eye(4)
    transform[:3, :3] = data.cam(camera).xmat.reshape(3, 3) @ _FLIP
    transform[:3, 3] = data.cam(camera).xpos
    return transform


def far_plane(model: mujoco.MjModel) -> float:
    """The far clip distance MuJoCo renders depth with (``zfar`` times the model's extent)."""
    return float(model.vis.map.zfar * model.stat.extent)


def depth_to_points(
    depth: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray, far: float
) -> np.ndarray:
    """World-frame points (H, W, 3) float32 of a metric z-depth image; background pixels are NaN."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    x = (u - intrinsic[0, 2]) / intrinsic[0, 0] * depth
    y = (v - intrinsic[1, 2]) / intrinsic[1, 1] * depth
    camera_points = np.stack([x, y, depth], axis=-1)
    world = camera_points @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    world[depth >= FAR_FRACTION * far] = np.nan
    return world.astype(np.float32)
