"""Pose representations shared by the suites, the data and the models (numpy only)."""

from __future__ import annotations

import numpy as np

POSE_SIZE = 9
"""A gripper pose as position (3) + 6-D rotation (6)."""


def rotation_6d(matrix: np.ndarray) -> np.ndarray:
    """First two columns of a 3x3 rotation matrix, column-major: (6,) (Zhou et al., 2019)."""
    matrix = np.asarray(matrix).reshape(3, 3)
    return np.concatenate([matrix[:, 0], matrix[:, 1]])
