"""Discretised gripper rotations: PerAct's and RVT-2's 3 x 72 Euler-angle bins.

PerAct (Shridhar et al., 2022) and RVT / RVT-2 (Goyal et al., 2023, 2024) predict a keyframe's rotation as
three classifications, one per extrinsic ``xyz`` Euler angle (scipy's lowercase convention, as RLBench),
each over ``360 / resolution`` bins (72 bins of 5 degrees): ``bin = round((angle + 180) / resolution)``,
with the bin for +180 wrapping onto the one for -180 (bin 0). Quaternions are canonicalised to ``w >= 0``
first (PerAct's action convention), so ``q`` and ``-q`` label alike.

Quaternions here are ``(w, x, y, z)``, scalar first, as everywhere in this library. Every function takes a
single quaternion / bin triple or a batch of them and returns the matching shape.

RVT's ``sensitive_gimble_fix`` is available as ``gimbal_fix=True``: near pitch +-90 degrees the x and z
angles are not unique, only their difference (pitch +90) or sum (pitch -90) is, so their bins jump between
modes a network struggles to fit. The fix snaps the pitch to exactly +-90 and moves the whole x angle into
z, leaving x = 0, the mode RVT's docstring names (RVT's code re-derives the angles with scipy, which zeroes
z instead).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

EULER_SEQUENCE = "xyz"
"""scipy's extrinsic x-y-z sequence, PerAct's and RVT's."""

GIMBAL_BAND_DEG = (89.0, 91.0)
"""Open band of |pitch| (degrees) that ``gimbal_fix`` snaps to 90, RVT's."""


def num_bins(resolution_deg: float = 5.0) -> int:
    """Bins per Euler axis (72 for 5 degrees); the resolution must divide 360 so the bins tile the circle."""
    count = round(360.0 / resolution_deg) if resolution_deg > 0 and math.isfinite(resolution_deg) else 0
    if count < 1 or not math.isclose(count * resolution_deg, 360.0):
        raise ValueError(f"resolution_deg must be a positive divisor of 360, got {resolution_deg}")
    return count


def _quaternions(q: np.ndarray) -> np.ndarray:
    """``q`` as a float (N, 4) batch, checked: shape (4,) or (N, 4), finite, non-zero."""
    q = np.asarray(q, dtype=np.float64)
    if q.ndim not in (1, 2) or q.shape[-1] != 4:
        raise ValueError(f"q must have shape (4,) or (N, 4) (w, x, y, z), got {q.shape}")
    batch = q.reshape(-1, 4)
    if not np.all(np.isfinite(batch)) or np.any(np.linalg.norm(batch, axis=1) == 0):
        raise ValueError("q must be finite and non-zero")
    return batch


def canonical_quaternion(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) ``(w, x, y, z)`` with ``w >= 0``: one representative of ``q`` and ``-q``.

    As PerAct, only the sign of ``w`` decides, so a quaternion with ``w == 0`` keeps its sign.
    """
    batch = _quaternions(q)
    batch = batch / np.linalg.norm(batch, axis=1, keepdims=True)
    batch = np.where(batch[:, :1] < 0, -batch, batch)
    return batch.reshape(np.shape(q))


def _wrap_deg(angle: np.ndarray) -> np.ndarray:
    """Angles in degrees, wrapped into [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def _gimbal_fix(euler: np.ndarray) -> np.ndarray:
    """Euler angles (N, 3) with pitches in the gimbal band snapped to +-90 and their x moved into z.

    At pitch +90, Ry(90) Rx(a) = Rz(-a) Ry(90), so Rz(c) Ry(90) Rx(a) = Rz(c - a) Ry(90) Rx(0); at pitch -90,
    likewise Rz(c) Ry(-90) Rx(a) = Rz(c + a) Ry(-90) Rx(0). Only the pitch snap (< 1 degree) changes the
    rotation.
    """
    low, high = GIMBAL_BAND_DEG
    pitch = euler[:, 1]
    up = (low < pitch) & (pitch < high)
    down = (-high < pitch) & (pitch < -low)
    fixed = euler.copy()
    fixed[up, 2] = euler[up, 2] - euler[up, 0]
    fixed[down, 2] = euler[down, 2] + euler[down, 0]
    fixed[up, 1], fixed[down, 1] = 90.0, -90.0
    snapped = up | down
    fixed[snapped, 0] = 0.0
    fixed[snapped, 2] = _wrap_deg(fixed[snapped, 2])
    return fixed


def quaternion_to_bins(q: np.ndarray, resolution_deg: float = 5.0, gimbal_fix: bool = False) -> np.ndarray:
    """Euler-angle bins ``(x, y, z)`` (int64, shape (3,) or (N, 3)) of quaternion(s) ``(w, x, y, z)``."""
    count = num_bins(resolution_deg)
    batch = canonical_quaternion(q).reshape(-1, 4)
    with warnings.catch_warnings():
        # At pitch exactly +-90 scipy warns and sets one angle to zero; the angles it returns are still exact.
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        euler = Rotation.from_quat(batch, scalar_first=True).as_euler(EULER_SEQUENCE, degrees=True)
    if gimbal_fix:
        euler = _gimbal_fix(euler)
    bins = np.round((euler + 180.0) / resolution_deg).astype(np.int64)
    bins[bins == count] = 0
    return bins.reshape(np.shape(q)[:-1] + (3,))


def bins_to_quaternion(bins: np.ndarray, resolution_deg: float = 5.0) -> np.ndarray:
    """Canonical quaternion(s) ``(w, x, y, z)``, ``w >= 0``, of Euler-angle bins ``(x, y, z)``."""
    count = num_bins(resolution_deg)
    bins = np.asarray(bins)
    if bins.ndim not in (1, 2) or bins.shape[-1] != 3:
        raise ValueError(f"bins must have shape (3,) or (N, 3), got {bins.shape}")
    if not np.issubdtype(bins.dtype, np.integer) or np.any((bins < 0) | (bins >= count)):
        raise ValueError(f"bins must be integers in [0, {count}) for resolution_deg={resolution_deg}")
    euler = bins.reshape(-1, 3) * resolution_deg - 180.0
    batch = Rotation.from_euler(EULER_SEQUENCE, euler, degrees=True).as_quat(scalar_first=True)
    return canonical_quaternion(batch).reshape(bins.shape[:-1] + (4,))
