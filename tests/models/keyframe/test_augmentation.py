"""RVT-2's SE(3) augmentation: bounds, rigid motion of cloud and label, identity, seeding, ranges."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from aloha_gpa.geometry import SCENE_BOUNDS
from aloha_gpa.models.keyframe.augmentation import quaternion_multiply, se3_augment, yaw_matrix

LOW, HIGH = torch.tensor(SCENE_BOUNDS[:3]), torch.tensor(SCENE_BOUNDS[3:])


def random_batch(batch: int, points: int = 64, seed: int = 0):
    """Clouds in the workspace, target positions in it (a quarter of them on its faces or corners)
    and random unit wxyz quaternions with w >= 0."""
    generator = torch.Generator().manual_seed(seed)
    cloud = LOW + (HIGH - LOW) * torch.rand(batch, points, 3, generator=generator)
    position = LOW + (HIGH - LOW) * torch.rand(batch, 3, generator=generator)
    edge = torch.rand(batch // 4, 3, generator=generator)
    position[: batch // 4] = torch.where(
        edge < 1 / 3, LOW, torch.where(edge < 2 / 3, HIGH, position[: batch // 4])
    )
    quaternion = torch.nn.functional.normalize(torch.randn(batch, 4, generator=generator), dim=-1)
    quaternion = torch.where(quaternion[:, :1] < 0, -quaternion, quaternion)
    return cloud, position, quaternion


def matrices(quaternion: torch.Tensor) -> np.ndarray:
    """(B, 3, 3) rotation matrices of wxyz quaternions, by scipy (xyzw)."""
    return Rotation.from_quat(quaternion.double().numpy()[:, [1, 2, 3, 0]]).as_matrix()


def yaw_of(before: torch.Tensor, after: torch.Tensor) -> np.ndarray:
    """The yaw (degrees) of the rotation taking ``before`` to ``after``: after = yaw ⊗ before."""
    conjugate = before * torch.tensor([1.0, -1.0, -1.0, -1.0])
    delta = quaternion_multiply(after, conjugate).double().numpy()
    delta *= np.sign(delta[:, :1])
    np.testing.assert_allclose(delta[:, 1:3], 0.0, atol=1e-6)  # a pure rotation about z
    return np.degrees(2 * np.arctan2(delta[:, 3], delta[:, 0]))


def test_action_stays_inside_the_bounds_even_from_the_edges():
    """Thousands of draws, a quarter from positions on the box's faces: position' in the box."""
    cloud, position, quaternion = random_batch(4000, points=1)
    for seed in range(3):
        _, moved, _ = se3_augment(
            cloud, position, quaternion, bounds=SCENE_BOUNDS, generator=torch.Generator().manual_seed(seed)
        )
        assert torch.all(moved >= LOW) and torch.all(moved <= HIGH)
    assert torch.any(moved == LOW) and torch.any(moved == HIGH)  # the clamp is hit, not avoided


def test_cloud_and_label_move_as_one_rigid_body():
    """Every point in the gripper frame, R_act^T (p - t), is the same before and after."""
    cloud, position, quaternion = random_batch(256)
    moved_cloud, moved_position, moved_quaternion = se3_augment(
        cloud, position, quaternion, bounds=SCENE_BOUNDS, generator=torch.Generator().manual_seed(1)
    )
    assert not torch.allclose(moved_cloud, cloud)

    def in_gripper_frame(points, t, q):
        offsets = points.double().numpy() - t.double().numpy()[:, None, :]
        return np.einsum("bji,bnj->bni", matrices(q), offsets)

    np.testing.assert_allclose(
        in_gripper_frame(moved_cloud, moved_position, moved_quaternion),
        in_gripper_frame(cloud, position, quaternion),
        atol=1e-5,
    )
    assert torch.all(moved_quaternion[:, 0] >= 0)
    np.testing.assert_allclose(moved_quaternion.norm(dim=-1), 1.0, atol=1e-6)


def test_no_yaw_and_no_translation_is_the_identity():
    cloud, position, quaternion = random_batch(32)
    out = se3_augment(cloud, position, quaternion, bounds=SCENE_BOUNDS, translation=0.0, yaw_deg=0.0)
    for result, given in zip(out, (cloud, position, quaternion), strict=True):
        torch.testing.assert_close(result, given, rtol=0, atol=1e-6)


def test_same_generator_seed_gives_the_same_output():
    """Seeded generators reproduce; another seed differs; the global generator follows torch.manual_seed."""
    batch = random_batch(16)

    def run(seed):
        return se3_augment(*batch, bounds=SCENE_BOUNDS, generator=torch.Generator().manual_seed(seed))

    for first, second in zip(run(3), run(3), strict=True):
        torch.testing.assert_close(first, second, rtol=0, atol=0)
    assert not torch.allclose(run(3)[1], run(4)[1])
    torch.manual_seed(5)
    first = se3_augment(*batch, bounds=SCENE_BOUNDS)
    torch.manual_seed(5)
    torch.testing.assert_close(se3_augment(*batch, bounds=SCENE_BOUNDS)[0], first[0], rtol=0, atol=0)


def test_ranges_of_the_shift_and_the_yaw():
    """From the centre (never clamped): |Δ| reaches ±12.5 cm per axis, yaw fills ±45°, both centred."""
    centre = (LOW + HIGH) / 2
    _, _, quaternion = random_batch(5000, points=1)
    position = centre.expand(5000, 3)
    cloud = position[:, None, :].clone()
    _, moved, rotated = se3_augment(
        cloud, position, quaternion, bounds=SCENE_BOUNDS, generator=torch.Generator().manual_seed(0)
    )
    shift = (moved - position).numpy()
    assert np.all(np.abs(shift) <= 0.125 + 1e-6) and np.all(np.abs(shift).max(axis=0) > 0.12)
    assert np.all(np.abs(shift.mean(axis=0)) < 0.01)
    yaw = yaw_of(quaternion, rotated)
    assert np.all(np.abs(yaw) <= 45.0 + 1e-3) and np.abs(yaw).max() > 44.0
    assert abs(yaw.mean()) < 2.0 and np.abs(yaw).mean() == pytest.approx(22.5, abs=1.5)


def test_helpers_agree_with_scipy():
    """yaw_matrix is a z rotation; quaternion_multiply composes rotations as matrices do."""
    angle = torch.tensor([0.3, -1.2], dtype=torch.float64)
    np.testing.assert_allclose(
        yaw_matrix(angle).numpy(), Rotation.from_euler("z", angle.numpy()[:, None]).as_matrix(), atol=1e-12
    )
    _, _, a = random_batch(8, seed=1)
    _, _, b = random_batch(8, seed=2)
    np.testing.assert_allclose(matrices(quaternion_multiply(a, b)), matrices(a) @ matrices(b), atol=1e-5)
    assert math.isclose(float(yaw_matrix(torch.tensor([math.pi / 2]))[0, 1, 0]), 1.0)


@pytest.mark.parametrize(
    ("shapes", "message"),
    [
        (((4, 8, 2), (4, 3), (4, 4)), r"^points: expected shape \(B, N, 3\), got \(4, 8, 2\)"),
        (((4, 8, 3), (3, 3), (4, 4)), r"^position: expected shape \(4, 3\), got \(3, 3\)"),
        (((4, 8, 3), (4, 3), (4, 3)), r"^quaternion: expected shape \(4, 4\), got \(4, 3\)"),
    ],
)
def test_wrong_shapes_are_errors_naming_the_argument(shapes, message):
    with pytest.raises(ValueError, match=message):
        se3_augment(*(torch.zeros(shape) for shape in shapes), bounds=SCENE_BOUNDS)
