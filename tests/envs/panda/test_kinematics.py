"""FK / IK of the Panda's TCP site: round trips, top-down targets in the task zone, failures."""

import numpy as np
import pytest

from aloha_gpa.envs.panda import scene
from aloha_gpa.envs.panda.constants import HOME_QPOS
from aloha_gpa.envs.panda.kinematics import (
    POSITION_TOLERANCE,
    ROTATION_TOLERANCE,
    Kinematics,
    quaternion_error,
)
from aloha_gpa.envs.panda.task import top_down_quaternion

MARGIN = 0.2
"""rad: random configurations stay this far inside the joint limits."""


@pytest.fixture(scope="module")
def kinematics() -> Kinematics:
    return Kinematics(scene.robot_spec().compile())


def random_configurations(kinematics: Kinematics, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(kinematics.lower + MARGIN, kinematics.upper - MARGIN, size=(count, 7))


def pose_errors(kinematics: Kinematics, qpos: np.ndarray, position, quaternion) -> tuple[float, float]:
    """Position (m) and rotation (rad) distance between FK at ``qpos`` and the pose."""
    current_position, current_quaternion = kinematics.forward(qpos)
    rotation = np.linalg.norm(quaternion_error(quaternion, current_quaternion))
    return float(np.linalg.norm(position - current_position)), float(rotation)


def round_trip_misses(kinematics: Kinematics, **solve_options) -> list[tuple[int, float, float]]:
    """FK -> IK (from a start 0.05 rad off) -> FK on 50 seeded configurations: the misses of
    0.1 mm / 0.05 deg as (index, mm, deg)."""
    rng = np.random.default_rng(1)
    misses = []
    for index, q in enumerate(random_configurations(kinematics, 50, seed=0)):
        position, quaternion = kinematics.forward(q)
        start = q + rng.uniform(-0.05, 0.05, size=7)
        solution = kinematics.solve(position, quaternion, start, **solve_options)
        assert np.all(solution.qpos >= kinematics.lower) and np.all(solution.qpos <= kinematics.upper)
        position_error, rotation_error = pose_errors(kinematics, solution.qpos, position, quaternion)
        assert position_error == pytest.approx(solution.position_error, abs=1e-12)
        if position_error >= POSITION_TOLERANCE or rotation_error >= ROTATION_TOLERANCE:
            misses.append((index, round(position_error * 1e3, 3), round(np.degrees(rotation_error), 3)))
    return misses


def test_fk_ik_round_trip_of_the_least_squares_core(kinematics):
    """Without the posture term, IK recovers the FK pose of 50 random configurations to 0.1 mm / 0.05 deg."""
    assert round_trip_misses(kinematics, posture_gain=0.0) == []


def test_fk_ik_round_trip_with_the_default_posture(kinematics):
    """With the default posture (HOME), IK recovers the same FK poses to 0.1 mm / 0.05 deg."""
    assert round_trip_misses(kinematics) == []


def reachable(kinematics: Kinematics, position, quaternion, rng) -> bool:
    """A reference reachability test: a posture-free solve from HOME or one of 4 random starts."""
    starts = [HOME_QPOS, *rng.uniform(kinematics.lower, kinematics.upper, size=(4, 7))]
    return any(
        kinematics.solve(position, quaternion, start, posture_gain=0.0, iterations=200).success
        for start in starts
    )


def top_down_targets(kinematics: Kinematics, x_max: float, count: int = 30, seed: int = 0) -> list:
    """``count`` seeded reachable top-down TCP targets with x in [0, x_max], y in [-0.3, 0.3],
    z in [0.77, 1.1] and yaw in [-pi/2, pi/2] (a parallel gripper's yaw is defined modulo pi)."""
    rng = np.random.default_rng(seed)
    targets = []
    while len(targets) < count:
        position = np.array([rng.uniform(0.0, x_max), rng.uniform(-0.3, 0.3), rng.uniform(0.77, 1.1)])
        quaternion = top_down_quaternion(rng.uniform(-np.pi / 2, np.pi / 2))
        if reachable(kinematics, position, quaternion, rng):
            targets.append((position, quaternion))
    return targets


def unsolved(kinematics: Kinematics, targets: list) -> list:
    """The targets IK from HOME does not solve to success and < 1 mm, as (position, mm)."""
    misses = []
    for position, quaternion in targets:
        solution = kinematics.solve(position, quaternion, HOME_QPOS)
        position_error, _ = pose_errors(kinematics, solution.qpos, position, quaternion)
        if not solution.success or position_error >= 1e-3:
            misses.append((np.round(position, 3).tolist(), round(position_error * 1e3, 3)))
    return misses


def test_top_down_targets_in_the_inner_task_zone(kinematics):
    """30 reachable top-down targets with x <= 0.35 m are solved from HOME with success and < 1 mm."""
    assert unsolved(kinematics, top_down_targets(kinematics, x_max=0.35)) == []


def test_top_down_targets_in_the_whole_task_zone(kinematics):
    """30 reachable top-down targets in the task zone (x <= 0.45 m) are solved from HOME, < 1 mm.

    Seed 0 draws [0.428, -0.282, 0.792], which a posture-free solve reaches to 0.1 mm but the
    default solve misses by 1.15 mm and reports as a failure (so the planner calls it unreachable).
    """
    assert unsolved(kinematics, top_down_targets(kinematics, x_max=0.45)) == []


def test_an_unreachable_target_reports_failure(kinematics):
    """A target 2 m from the base is not reached: success is False and the error is the shortfall."""
    solution = kinematics.solve(np.array([2.0, 0.0, 1.0]), top_down_quaternion(0.0), HOME_QPOS)
    assert not solution.success
    assert solution.position_error > 1.0
    assert np.all(solution.qpos >= kinematics.lower) and np.all(solution.qpos <= kinematics.upper)


def test_quaternion_error():
    """Identical (or sign-flipped) quaternions give 0; a 90 deg turn about z gives pi/2 about +z."""
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(quaternion_error(identity, identity), 0.0, atol=1e-12)
    quaternion = top_down_quaternion(0.7)
    np.testing.assert_allclose(quaternion_error(quaternion, quaternion), 0.0, atol=1e-12)
    np.testing.assert_allclose(quaternion_error(quaternion, -quaternion), 0.0, atol=1e-7)
    quarter_turn = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    error = quaternion_error(quarter_turn, identity)
    assert np.linalg.norm(error) == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(error, [0.0, 0.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(quaternion_error(identity, quarter_turn), [0.0, 0.0, -np.pi / 2], atol=1e-12)


def test_a_start_already_at_the_target_is_returned_unchanged(kinematics):
    """Solving for HOME's own TCP pose from HOME returns HOME itself, with zero errors."""
    position, quaternion = kinematics.forward(HOME_QPOS)
    solution = kinematics.solve(position, quaternion, HOME_QPOS)
    assert solution.success
    np.testing.assert_array_equal(solution.qpos, HOME_QPOS)
    assert solution.position_error == 0.0 and solution.rotation_error == 0.0
