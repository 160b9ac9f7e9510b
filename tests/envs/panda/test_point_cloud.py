"""The Panda suite's point clouds: rendered depth -> world points on known faces, across cameras."""

import itertools

import mujoco
import numpy as np
import pytest
from scipy.spatial import cKDTree

from aloha_gpa.envs import RenderConfig, load
from aloha_gpa.envs.panda import cameras
from aloha_gpa.envs.panda.constants import BASE_POSITION, CAMERAS, TABLE_HALF_SIZE, TABLE_TOP_Z
from aloha_gpa.envs.panda.tasks.meat_off_grill import GRILL_HALF, GRILL_TOP, SIDE_HALF

SIZE = (128, 128)
FIXED = ("front", "left_shoulder", "right_shoulder")


@pytest.fixture(scope="module")
def scene():
    """meat_off_grill (seed 3, variation 0) at its first frame: (env, observation)."""
    env = load("meat_off_grill", seed=3, variation=0, render=RenderConfig.fast(), image_size=SIZE)
    observation = env.reset().observation
    yield env, observation
    env.task.close()


def in_frame(points: np.ndarray, physics, body: str) -> np.ndarray:
    """``points`` (N, 3) in the frame of ``body`` (position and turn)."""
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, physics.body_quaternion(body))
    return (points - physics.body_position(body)) @ rotation.reshape(3, 3)


def valid_points(observation, camera: str) -> np.ndarray:
    cloud = observation["point_cloud"][camera].reshape(-1, 3).astype(np.float64)
    return cloud[~np.isnan(cloud[:, 0])]


def on_grill_face(points: np.ndarray, physics) -> np.ndarray:
    """Points whose xy fall on the grill's top face, clear of the bars and the meats (|x| 6-10 cm)."""
    local = in_frame(points, physics, "grill")
    x, y = np.abs(local[:, 0]), np.abs(local[:, 1])
    return (x > 0.06) & (x < GRILL_HALF[0] - 0.02) & (y < GRILL_HALF[1] - 0.01)


def on_free_table(points: np.ndarray, physics) -> np.ndarray:
    """Points with xy on the table top, 2 cm inside its edges, clear of the grill, its side mark
    and the robot's base, and below the height of anything standing there (the arm is above)."""
    half_x, half_y, centre_x = TABLE_HALF_SIZE
    inside = (np.abs(points[:, 0] - centre_x) < half_x - 0.02) & (np.abs(points[:, 1]) < half_y - 0.02)
    grill = in_frame(points, physics, "grill")
    near_grill = (np.abs(grill[:, 0]) < GRILL_HALF[0] + 0.03) & (np.abs(grill[:, 1]) < GRILL_HALF[1] + 0.03)
    side = in_frame(points, physics, "grill_side")
    near_side = (np.abs(side[:, 0]) < SIDE_HALF[0] + 0.02) & (np.abs(side[:, 1]) < SIDE_HALF[1] + 0.02)
    near_base = np.hypot(points[:, 0] - BASE_POSITION[0], points[:, 1] - BASE_POSITION[1]) < 0.2
    low = points[:, 2] < TABLE_TOP_Z + 0.05
    return inside & low & ~near_grill & ~near_side & ~near_base


def test_front_points_on_the_grill_top_lie_on_the_face(scene):
    """The front camera's points over the grill's top face are at the face's height, within 1 mm."""
    env, observation = scene
    points = valid_points(observation, "front")
    face = points[on_grill_face(points, env.physics)]
    assert len(face) > 30
    face_height = env.physics.body_position("grill")[2] + 2 * GRILL_HALF[2]
    assert face_height == pytest.approx(GRILL_TOP)
    np.testing.assert_allclose(face[:, 2], GRILL_TOP, atol=1e-3)


@pytest.mark.parametrize("camera", CAMERAS)
def test_points_on_the_free_table_top_lie_on_it(scene, camera):
    """Each camera's points on the table top, away from the objects, are at TABLE_TOP_Z within 1 mm."""
    env, observation = scene
    points = valid_points(observation, camera)
    table = points[on_free_table(points, env.physics)]
    assert len(table) > 1000
    np.testing.assert_allclose(table[:, 2], TABLE_TOP_Z, atol=1e-3)
    grill_face = points[on_grill_face(points, env.physics)]
    np.testing.assert_allclose(grill_face[:, 2], GRILL_TOP, atol=1e-3)


def project(point: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray) -> tuple[np.ndarray, float]:
    """A world point's image position (u, v) in pixels (pixel i spans [i, i + 1)) and its z-depth."""
    camera_point = extrinsic[:3, :3].T @ (point - extrinsic[:3, 3])
    pixel = intrinsic @ (camera_point / camera_point[2])
    return pixel[:2], float(camera_point[2])


def common_points(observation, physics, camera: str, other: str) -> np.ndarray:
    """``camera``'s free-table and grill-face points that lie inside ``other``'s field of view."""
    points = valid_points(observation, camera)
    keep = on_free_table(points, physics) | (
        on_grill_face(points, physics) & (np.abs(points[:, 2] - GRILL_TOP) < 0.005)
    )
    points = points[keep]
    intrinsic, extrinsic = observation["intrinsics"][other], observation["extrinsics"][other]
    camera_points = (points - extrinsic[:3, 3]) @ extrinsic[:3, :3]
    pixels = camera_points @ intrinsic.T
    u, v = pixels[:, 0] / pixels[:, 2], pixels[:, 1] / pixels[:, 2]
    seen = (camera_points[:, 2] > 0) & (u > 1) & (u < SIZE[1] - 1) & (v > 1) & (v < SIZE[0] - 1)
    return points[seen]


@pytest.mark.parametrize(("camera", "other"), [*itertools.combinations(FIXED, 2), ("wrist", "front")])
def test_the_cameras_clouds_agree_where_they_overlap(scene, camera, other):
    """Over the surfaces both see (free table, grill top), the sparser cloud's median nearest-neighbour
    distance to the denser one is under 5 mm. (The other way round it measures the sparser camera's
    pixel footprint instead: front's is about 8 x 15 mm on the table.)"""
    env, observation = scene
    ours = common_points(observation, env.physics, camera, other)
    theirs = common_points(observation, env.physics, other, camera)
    assert len(ours) > 1000 and len(theirs) > 1000
    sparse, dense = sorted((ours, theirs), key=len)
    distances, _ = cKDTree(dense).query(sparse)
    assert np.median(distances) < 5e-3


@pytest.mark.parametrize("camera", CAMERAS)
def test_background_pixels_are_nan(scene, camera):
    """Exactly the pixels at the far plane are NaN (all three coordinates); the front camera sees sky."""
    env, observation = scene
    depth, cloud = observation["depth"][camera], observation["point_cloud"][camera]
    far = cameras.far_plane(env.physics.model.ptr)
    background = depth >= cameras.FAR_FRACTION * far
    np.testing.assert_array_equal(np.isnan(cloud), np.repeat(background[..., None], 3, axis=-1))
    assert np.isfinite(cloud[~background]).all()
    assert depth[~background].max() < 10.0  # real surfaces are metres away, the far plane ~100 m
    if camera == "front":  # its top rows look over the floor's far edge
        assert background[0].mean() > 0.5
        assert not background[SIZE[0] // 2 :].any()


def test_intrinsics(scene):
    """fx = fy = 64 / tan(20 deg) = 175.84 px for the fixed cameras, 110.85 for the wrist; cx = cy = 64."""
    _, observation = scene
    for camera in CAMERAS:
        intrinsic = observation["intrinsics"][camera]
        focal = 175.84 if camera in FIXED else 110.85
        assert intrinsic[0, 0] == pytest.approx(focal, abs=0.01)
        assert intrinsic[1, 1] == intrinsic[0, 0]
        np.testing.assert_array_equal(intrinsic[:, 2], [64.0, 64.0, 1.0])
        assert intrinsic[0, 1] == intrinsic[1, 0] == intrinsic[2, 0] == intrinsic[2, 1] == 0.0
    assert observation["intrinsics"]["front"][0, 0] == pytest.approx(64 / np.tan(np.radians(20)))
    assert observation["intrinsics"]["wrist"][0, 0] == pytest.approx(64 / np.tan(np.radians(30)))


def bilinear(cloud: np.ndarray, pixel: np.ndarray) -> np.ndarray:
    """``cloud`` (H, W, 3) interpolated at image position ``pixel`` (pixel centres at i + 0.5)."""
    x, y = pixel - 0.5
    column, row = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - column, y - row
    patch = cloud[row : row + 2, column : column + 2].astype(np.float64)
    top = patch[0, 0] * (1 - fx) + patch[0, 1] * fx
    bottom = patch[1, 0] * (1 - fx) + patch[1, 1] * fx
    return top * (1 - fy) + bottom * fy


@pytest.mark.parametrize("camera", CAMERAS)
def test_extrinsics_are_rigid_and_project_a_known_point_back(scene, camera):
    """[R | t] is rigid (R orthonormal, det 1); a known point on the grill's top face projects to a
    pixel whose depth matches its own and whose world point (interpolated at the projection) is
    within 5 mm of it. The point is 8 cm from the face's centre along the grill's +x: clear of the
    meats and, unlike the centre, not hidden from the right shoulder camera by the arm."""
    env, observation = scene
    extrinsic, intrinsic = observation["extrinsics"][camera], observation["intrinsics"][camera]
    rotation = extrinsic[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-9)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_array_equal(extrinsic[3], [0.0, 0.0, 0.0, 1.0])
    grill = np.empty(9)
    mujoco.mju_quat2Mat(grill, env.physics.body_quaternion("grill"))
    point = env.physics.body_position("grill") + grill.reshape(3, 3) @ [0.08, 0.0, 2 * GRILL_HALF[2]]
    pixel, depth = project(point, intrinsic, extrinsic)
    assert np.all(pixel > 1) and np.all(pixel < np.array(SIZE[::-1]) - 1) and depth > 0
    column, row = np.floor(pixel).astype(int)
    assert observation["depth"][camera][row, column] == pytest.approx(depth, abs=0.01)
    np.testing.assert_allclose(bilinear(observation["point_cloud"][camera], pixel), point, atol=5e-3)


def test_observation_point_cloud_is_depth_to_points_of_its_depth(scene):
    """Each camera's ``point_cloud`` is ``depth_to_points`` of its ``depth``, ``intrinsics`` and
    ``extrinsics``; those are the cameras module's, at the current state, in the stated dtypes."""
    env, observation = scene
    model, data = env.physics.model.ptr, env.physics.data.ptr
    far = cameras.far_plane(model)
    for camera in CAMERAS:
        depth, cloud = observation["depth"][camera], observation["point_cloud"][camera]
        assert depth.shape == SIZE and depth.dtype == np.float32
        assert cloud.shape == (*SIZE, 3) and cloud.dtype == np.float32
        assert observation["rgb"][camera].shape == (*SIZE, 3)
        intrinsic, extrinsic = observation["intrinsics"][camera], observation["extrinsics"][camera]
        np.testing.assert_array_equal(intrinsic, cameras.intrinsics(model, camera, SIZE))
        np.testing.assert_array_equal(extrinsic, cameras.extrinsics(data, camera))
        np.testing.assert_array_equal(cloud, cameras.depth_to_points(depth, intrinsic, extrinsic, far))
