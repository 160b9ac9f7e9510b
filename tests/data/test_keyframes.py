"""PerAct's keyframe heuristic on hand-made trajectories, against hand-computed keyframe lists."""

import numpy as np
import pytest

from aloha_gpa.data.keyframe.heuristic import discover_keyframes

OPEN, CLOSED = 1.0, 0.0
JOINTS = 6


def trajectory(*segments: tuple[int, float]) -> np.ndarray:
    """(T, JOINTS) joint velocities from ``(frames, speed)`` segments: speed 0 is a dwell."""
    return np.concatenate([np.full((frames, JOINTS), speed) for frames, speed in segments])


def gripper(length: int, *changes: tuple[int, float], start: float = OPEN) -> np.ndarray:
    """(T,) gripper states starting at ``start`` and set to ``state`` from each ``(frame, state)`` on."""
    states = np.full(length, start)
    for frame, state in changes:
        states[frame:] = state
    return states


def test_a_pick_finds_the_dwell_starts_the_gripper_changes_and_the_last_frame():
    # move 0-7, dwell 8-12 (close at 10), carry 13-22, dwell 23-27 (open at 25), retreat 28-36, dwell 37-39
    velocities = trajectory((8, 1.0), (5, 0.0), (10, 1.0), (5, 0.0), (9, 1.0), (3, 0.0))
    states = gripper(40, (10, CLOSED), (25, OPEN))
    assert discover_keyframes(velocities, states) == [8, 10, 23, 25, 37, 39]


@pytest.mark.parametrize(
    ("dwell", "expected"),
    [(1, [10]), (5, [10]), (6, [10, 15]), (10, [10, 15]), (11, [10, 15, 20]), (12, [10, 15, 20])],
)
def test_the_buffer_allows_one_stop_per_five_frames_of_a_long_dwell(dwell, expected):
    velocities = trajectory((10, 1.0), (dwell, 0.0), (10, 1.0))
    length = len(velocities)
    assert discover_keyframes(velocities, gripper(length)) == [*expected, length - 1]


def test_the_buffer_length_is_a_parameter():
    velocities = trajectory((10, 1.0), (8, 0.0), (10, 1.0))
    assert discover_keyframes(velocities, gripper(28), stop_buffer=2) == [10, 13, 16, 27]
    assert discover_keyframes(velocities, gripper(28), stop_buffer=0) == [*range(10, 18), 27]


@pytest.mark.parametrize("frame", [1, 2, 7, 26, 27])
def test_a_gripper_change_is_a_keyframe(frame):
    velocities = trajectory((30, 1.0))
    assert discover_keyframes(velocities, gripper(30, (frame, CLOSED))) == [frame, 29]


def test_a_gripper_change_delays_a_stop_by_two_frames():
    # Arrives and closes at frame 10: frames 10 and 11 still see the open state at i - 1 or i - 2.
    velocities = trajectory((10, 1.0), (5, 0.0), (10, 1.0))
    assert discover_keyframes(velocities, gripper(25, (10, CLOSED))) == [10, 12, 24]


def test_of_two_adjacent_last_keyframes_the_penultimate_is_dropped():
    velocities = trajectory((20, 1.0))
    assert discover_keyframes(velocities, gripper(20, (18, CLOSED))) == [19]
    # Only the last pair is checked, once: earlier adjacent keyframes stay.
    assert discover_keyframes(velocities, gripper(20, (5, CLOSED), (6, OPEN))) == [5, 6, 19]
    assert discover_keyframes(velocities, gripper(20, (17, CLOSED), (18, OPEN))) == [17, 19]


def test_the_last_two_frames_are_never_stops():
    assert discover_keyframes(trajectory((17, 1.0), (3, 0.0)), gripper(20)) == [17, 19]
    assert discover_keyframes(trajectory((18, 1.0), (2, 0.0)), gripper(20)) == [19]


def test_a_rest_at_the_start_arms_the_buffer_unless_the_gripper_ends_in_another_state():
    velocities = trajectory((8, 0.0), (12, 1.0))
    # Frame 0 is a stop (not a keyframe) and suppresses 1-4: the rest yields frame 5.
    assert discover_keyframes(velocities, gripper(20)) == [5, 19]
    # PerAct's i - 1, i - 2 wrap to the closed end at frames 0 and 1, so the first stop is frame 2.
    assert discover_keyframes(velocities, gripper(20, (15, CLOSED))) == [2, 7, 15, 19]


def test_a_slow_approach_stops_before_the_waypoint_so_the_motion_must_be_designed():
    # Slowing to 0.08 (< stopping_delta) for the last 6 frames before a dwell at 16-20: the stops land at
    # 10 and 15, and the buffer of the stop at 15 hides the arrival at 16.
    slow = trajectory((10, 1.0), (6, 0.08), (5, 0.0), (9, 1.0))
    assert discover_keyframes(slow, gripper(30)) == [10, 15, 20, 29]
    designed = trajectory((16, 1.0), (5, 0.0), (9, 1.0))
    assert discover_keyframes(designed, gripper(30)) == [16, 29]


def test_the_velocity_threshold_is_inclusive_and_per_joint():
    velocities = trajectory((10, 1.0), (5, 0.1), (10, 1.0))
    assert discover_keyframes(velocities, gripper(25)) == [10, 24]
    velocities[10:15, 3] = 0.11
    assert discover_keyframes(velocities, gripper(25)) == [24]


def test_one_or_two_frames():
    assert discover_keyframes(np.zeros((1, JOINTS)), gripper(1)) == []
    assert discover_keyframes(np.zeros((2, JOINTS)), gripper(2)) == [1]


@pytest.mark.parametrize(
    ("velocities", "states", "kwargs", "argument"),
    [
        (np.zeros(10), gripper(10), {}, "joint_velocities"),
        (np.zeros((0, JOINTS)), gripper(0), {}, "joint_velocities"),
        (np.zeros((10, 0)), gripper(10), {}, "joint_velocities"),
        (np.zeros((10, JOINTS)), gripper(9), {}, "gripper_open"),
        (np.zeros((10, JOINTS)), np.ones((10, 1)), {}, "gripper_open"),
        (np.zeros((10, JOINTS)), gripper(10), {"stopping_delta": -0.1}, "stopping_delta"),
        (np.zeros((10, JOINTS)), gripper(10), {"stop_buffer": -1}, "stop_buffer"),
        (np.zeros((10, JOINTS)), gripper(10), {"stop_buffer": 1.5}, "stop_buffer"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(velocities, states, kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        discover_keyframes(velocities, states, **kwargs)
