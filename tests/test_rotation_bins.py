"""PerAct / RVT rotation bins: round trips, scipy's Euler convention, w >= 0, batching, the gimbal fix."""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aloha_gpa.rotation_bins import (
    bins_to_quaternion,
    canonical_quaternion,
    num_bins,
    quaternion_to_bins,
)

HALF_BIN = 2.5  # degrees, for the default 5-degree resolution
EPS = 0.05  # degrees: second-order slack on the first-order geodesic bound, and round-off


def random_quaternions(count: int, seed: int = 0) -> np.ndarray:
    """(count, 4) uniformly random rotations, wxyz, of both signs of w."""
    return Rotation.random(count, rng=np.random.default_rng(seed)).as_quat(scalar_first=True)


def near_gimbal_lock(count: int = 200, seed: int = 1) -> np.ndarray:
    """(count, 4) rotations with |pitch| in [85, 90], wxyz."""
    rng = np.random.default_rng(seed)
    pitch = rng.uniform(85, 90, count) * rng.choice([-1, 1], count)
    euler = np.stack([rng.uniform(-180, 180, count), pitch, rng.uniform(-180, 180, count)], axis=1)
    return Rotation.from_euler("xyz", euler, degrees=True).as_quat(scalar_first=True)


def euler_deg(q: np.ndarray) -> np.ndarray:
    """scipy's extrinsic xyz Euler angles (degrees), quiet at gimbal lock (decoded pitch bins 18, 54)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        return Rotation.from_quat(q, scalar_first=True).as_euler("xyz", degrees=True)


def geodesic_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle (degrees) of the rotation between ``q1`` and ``q2``."""
    r1, r2 = Rotation.from_quat(q1, scalar_first=True), Rotation.from_quat(q2, scalar_first=True)
    return np.degrees((r1.inv() * r2).magnitude())


def test_round_trip_is_within_half_a_bin_per_axis_away_from_gimbal_lock():
    q = random_quaternions(2000)
    decoded = bins_to_quaternion(quaternion_to_bins(q))
    original, recovered = euler_deg(q), euler_deg(decoded)
    away = np.abs(original[:, 1]) < 85
    assert away.sum() > 1900
    difference = (recovered - original + 180) % 360 - 180
    assert np.abs(difference[away]).max() <= HALF_BIN + 1e-9


@pytest.mark.parametrize("gimbal_fix", [False, True])
def test_round_trip_is_within_the_geodesic_bound_including_near_gimbal_lock(gimbal_fix):
    """Half a bin on each axis moves the rotation by up to 2.5 * sqrt(3 + 2 |sin pitch|) degrees to first
    order (the x and z axes are not orthogonal: cos of their angle is -sin pitch), up to sqrt(5) * 2.5, not
    sqrt(3) * 2.5, which random rotations exceed already at moderate pitch."""
    q = np.concatenate([random_quaternions(2000), near_gimbal_lock()])
    error = geodesic_deg(q, bins_to_quaternion(quaternion_to_bins(q, gimbal_fix=gimbal_fix)))
    bound = HALF_BIN * np.sqrt(3 + 2 * np.abs(np.sin(np.radians(euler_deg(q)[:, 1]))))
    assert np.all(error <= bound + EPS)
    assert error.max() <= np.sqrt(5) * HALF_BIN + EPS
    assert error.max() > np.sqrt(3) * HALF_BIN


def test_bins_decode_to_themselves_away_from_the_pitch_limits():
    # Pitch bins 18 and 54 are +-90 (gimbal lock), beyond them pitch leaves scipy's [-90, 90].
    x, y, z = np.meshgrid(np.arange(72), np.arange(19, 54), np.arange(72), indexing="ij")
    bins = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    np.testing.assert_array_equal(quaternion_to_bins(bins_to_quaternion(bins)), bins)


@pytest.mark.parametrize(
    ("q", "bins"),
    [
        ([1, 0, 0, 0], [36, 36, 36]),  # identity
        ([np.sqrt(0.5), np.sqrt(0.5), 0, 0], [54, 36, 36]),  # 90 degrees about world x
        ([np.sqrt(0.5), 0, np.sqrt(0.5), 0], [36, 54, 36]),  # 90 degrees about world y: gimbal lock
        ([0.5, 0.5, 0.5, 0.5], [54, 36, 54]),  # Rz(90) Rx(90): x first, then z, both about world axes
        ([0, 1, 0, 0], [0, 36, 36]),  # top-down gripper, roll 180 about x: +-180 wraps to bin 0
        ([0, 0, 1, 0], [0, 36, 0]),  # 180 about y = Rz(180) Rx(180): both wrap
    ],
)
def test_bins_follow_scipys_extrinsic_xyz_convention(q, bins):
    np.testing.assert_array_equal(quaternion_to_bins(np.array(q, dtype=float)), bins)


def test_q_and_minus_q_are_one_canonical_quaternion_with_the_same_bins():
    q = random_quaternions(500) * 3.0  # not unit either
    canonical = canonical_quaternion(q)
    np.testing.assert_allclose(canonical, canonical_quaternion(-q))
    np.testing.assert_allclose(np.linalg.norm(canonical, axis=1), 1.0)
    assert np.all(canonical[:, 0] >= 0)
    np.testing.assert_allclose(np.abs(np.sum(canonical * q, axis=1)), 3.0)  # same rotation
    np.testing.assert_array_equal(quaternion_to_bins(q), quaternion_to_bins(-q))


def test_decoded_quaternions_are_canonical():
    bins = np.random.default_rng(2).integers(0, 72, (500, 3))
    q = bins_to_quaternion(bins)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)


def test_a_batch_is_the_stack_of_its_singles():
    q = random_quaternions(20, seed=3)
    bins = quaternion_to_bins(q, gimbal_fix=True)
    assert bins.shape == (20, 3) and bins.dtype == np.int64
    assert quaternion_to_bins(q[0]).shape == (3,)
    np.testing.assert_array_equal(bins, [quaternion_to_bins(one, gimbal_fix=True) for one in q])
    decoded = bins_to_quaternion(bins)
    assert decoded.shape == (20, 4)
    np.testing.assert_allclose(decoded, [bins_to_quaternion(one) for one in bins])
    np.testing.assert_allclose(canonical_quaternion(q), [canonical_quaternion(one) for one in q])


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize(
    ("euler", "fixed", "plain"),
    [
        ((30, 89.5, 40), (36, 54, 38), (42, 54, 44)),  # pitch +90: z - x is what matters
        ((30, -89.5, 40), (36, 18, 50), (42, 18, 44)),  # pitch -90: z + x is what matters
        ((100, 89.5, -100), (36, 54, 68), (56, 54, 16)),  # z - x = -200 wraps to 160
        ((0, 90, 50), (36, 54, 46), (26, 54, 36)),  # exact lock: scipy zeroes z, the fix moves x into z
    ],
)
def test_the_gimbal_fix_puts_the_x_angle_into_z(euler, fixed, plain):
    q = Rotation.from_euler("xyz", euler, degrees=True).as_quat(scalar_first=True)
    np.testing.assert_array_equal(quaternion_to_bins(q, gimbal_fix=True), fixed)
    np.testing.assert_array_equal(quaternion_to_bins(q), plain)
    # The pitch snap (<= 1 degree) and half a z bin, on orthogonal axes.
    assert geodesic_deg(q, bins_to_quaternion(np.array(fixed))) <= np.hypot(1.0, HALF_BIN) + EPS


def test_the_gimbal_fix_leaves_pitches_outside_89_to_91_alone():
    q = random_quaternions(2000, seed=4)
    outside = np.abs(np.abs(euler_deg(q)[:, 1]) - 90) >= 1
    np.testing.assert_array_equal(
        quaternion_to_bins(q[outside], gimbal_fix=True), quaternion_to_bins(q[outside])
    )


def test_num_bins():
    assert num_bins() == 72
    assert num_bins(2.5) == 144
    assert num_bins(360) == 1
    assert quaternion_to_bins(np.array([1.0, 0, 0, 0]), resolution_deg=10).tolist() == [18, 18, 18]


@pytest.mark.parametrize("resolution", [0, -5, 7, 500, float("nan"), float("inf")])
def test_a_resolution_that_does_not_divide_360_raises(resolution):
    with pytest.raises(ValueError, match="resolution_deg"):
        num_bins(resolution)
    with pytest.raises(ValueError, match="resolution_deg"):
        quaternion_to_bins(np.array([1.0, 0, 0, 0]), resolution_deg=resolution)


@pytest.mark.parametrize(
    "bins", [[72, 0, 0], [0, -1, 0], [[1, 2, 3], [4, 5, 80]], [1.0, 2.0, 3.0], [1, 2], [[[1, 2, 3]]]]
)
def test_bad_bins_raise(bins):
    with pytest.raises(ValueError, match="bins"):
        bins_to_quaternion(np.array(bins))


@pytest.mark.parametrize("q", [[1, 0, 0], [[[1, 0, 0, 0]]], [0, 0, 0, 0], [np.nan, 0, 0, 1]])
def test_bad_quaternions_raise(q):
    with pytest.raises(ValueError, match="q must"):
        quaternion_to_bins(np.array(q, dtype=float))
    with pytest.raises(ValueError, match="q must"):
        canonical_quaternion(np.array(q, dtype=float))
