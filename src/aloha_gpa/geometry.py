"""Pose representations and the Panda workspace, shared by suites, data and models (numpy only)."""

from __future__ import annotations

import numpy as np

POSE_SIZE = 9
"""A gripper pose as position (3) + 6-D rotation (6)."""

SCENE_BOUNDS: tuple[float, float, float, float, float, float] = (-0.3, -0.5, 0.6, 0.7, 0.5, 1.6)
"""RVT's workspace cube (x0, y0, z0, x1, y1, z1), metres: the Panda scene's table top and task
objects lie in it, and the keyframe policies' virtual views look at it (their default bounds)."""


def rotation_6d(matrix: np.ndarray) -> np.ndarray:
    """First two columns of a 3x3 rotation matrix, column-major: (6,) (Zhou et al., 2019)."""
    matrix = np.asarray(matrix).reshape(3, 3)
    return np.concatenate([matrix[:, 0], matrix[:, 1]])
