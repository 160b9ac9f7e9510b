"""The Panda motion layer on meat_off_grill: rest at waypoints, no spurious stops, gripper keyframes,
collision-aware detours, keyframe actions and the ``low_dim_state`` layout."""

import itertools

import numpy as np
import pytest

from aloha_gpa.envs import load
from aloha_gpa.envs.panda.constants import FINGER_OPEN, MAX_KEYFRAMES
from aloha_gpa.envs.panda.kinematics import quaternion_error
from aloha_gpa.envs.panda.motion import DWELL_STEPS, REST_SPEED, MotionController, MotionError, Waypoint
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.task import top_down_quaternion


@pytest.fixture(scope="module")
def env():
    return load("meat_off_grill", seed=0, variation=0, cameras=())


class Recorder:
    """A reset episode (seed 0) under a MotionController that keeps every frame's observation."""

    def __init__(self, env) -> None:
        env.task.random.seed(0)
        time_step = env.reset()
        assert env.task.variation == 0  # the chicken
        self.env = env
        self.frames = [time_step.observation]
        self.checks: list = []
        self.controller = MotionController(env, on_step=self._record)
        self.controller.reset()

    def _record(self, time_step) -> None:
        self.frames.append(time_step.observation)
        for check in self.checks:
            check()

    def speeds(self, frame: int) -> float:
        """The fastest arm joint's speed (rad/s) at ``frame``."""
        return float(np.abs(self.frames[frame]["joint_velocities"]).max())

    def tcp_errors(self, frame: int, waypoint: Waypoint) -> tuple[float, float]:
        """TCP distance (m) and angle (deg) from ``waypoint`` at ``frame``."""
        pose = self.frames[frame]["tcp_pose"]
        angle = np.linalg.norm(quaternion_error(np.asarray(waypoint.quaternion), pose[3:]))
        return float(np.linalg.norm(pose[:3] - waypoint.position)), float(np.degrees(angle))


def run_waypoints(recorder: Recorder) -> list[tuple[Waypoint, int, list[int]]]:
    """Execute the task's script: per waypoint, (waypoint, frame before the move, keyframes)."""
    waypoints = recorder.env.task.definition.waypoints(recorder.env.physics)
    moves = []
    for index, waypoint in enumerate(waypoints):
        start = recorder.controller.frame
        keyframes = recorder.controller.execute(waypoint, last=index == len(waypoints) - 1)
        assert recorder.controller.frame == len(recorder.frames) - 1
        moves.append((waypoint, start, keyframes))
    return moves


@pytest.fixture(scope="module")
def scripted(env):
    """meat_off_grill's six waypoints executed once (seed 0): (recorder, moves)."""
    recorder = Recorder(env)
    return recorder, run_waypoints(recorder)


def test_the_arm_rests_at_each_waypoint(scripted):
    """At each stop frame every joint is slower than REST_SPEED with the TCP within 4 mm / 1 deg of
    the waypoint; when ``execute`` returns after a dwell it is within 1.5 mm."""
    recorder, moves = scripted
    returns = [start for _, start, _ in moves[1:]] + [recorder.controller.frame]
    for (waypoint, _, keyframes), returned in zip(moves, returns, strict=True):
        dwelled = returned > keyframes[0]  # the last waypoint returns at its stop frame
        for frame, tolerance in ((keyframes[0], 4e-3), (returned, 1.5e-3 if dwelled else 4e-3)):
            assert recorder.speeds(frame) < REST_SPEED, frame
            distance, angle = recorder.tcp_errors(frame, waypoint)
            assert distance < tolerance and angle < 1.0, (frame, distance, angle)
    assert recorder.env.task.definition.success(recorder.env.physics)


def test_the_arm_never_seems_stopped_during_a_move(scripted):
    """From a move's second frame to the frame before its stop, some joint is faster than REST_SPEED."""
    recorder, moves = scripted
    for _, start, keyframes in moves:
        stop = keyframes[0]
        assert stop - start > 3
        slow = [frame for frame in range(start + 2, stop) if recorder.speeds(frame) < REST_SPEED]
        assert slow == [], (start, stop)


def gripper_moves(recorder: Recorder, moves) -> dict[str, tuple[int, int, float]]:
    """The grasp's and the release's (stop frame, gripper-change frame, state before)."""
    states = [frame["gripper_open"][0] for frame in recorder.frames]
    found = {}
    for waypoint, start, keyframes in moves:
        if float(waypoint.gripper_open) == states[start]:
            assert len(keyframes) == 1  # a waypoint that keeps the gripper: the stop frame only
            continue
        stop, change = keyframes
        found["release" if waypoint.gripper_open else "grasp"] = (stop, change, states[start])
    assert sorted(found) == ["grasp", "release"]
    return found


def test_a_gripper_waypoint_gives_a_stop_and_a_change_keyframe(scripted):
    """The grasp and the release each give two keyframes [k, c]: the gripper state is constant over
    k - 2 .. k + 1 (so PerAct's heuristic accepts the stop at k) and flips at c, within the dwell."""
    recorder, moves = scripted
    states = [frame["gripper_open"][0] for frame in recorder.frames]
    for stop, change, before in gripper_moves(recorder, moves).values():
        assert states[stop - 2] == states[stop - 1] == states[stop] == states[stop + 1] == before
        assert stop + 2 <= change <= stop + DWELL_STEPS
        assert all(state == before for state in states[stop:change])
        assert states[change] == 1.0 - before


def test_the_dwell_ends_at_most_one_frame_after_the_gripper_change(scripted):
    """The next move starts DWELL_STEPS after the stop, or right after a slower gripper change, so
    the arm moves again before PerAct's stop buffer runs out."""
    _recorder, moves = scripted
    for (_, _, keyframes), (_, next_start, _) in itertools.pairwise(moves):
        stop = keyframes[0]
        expected = max(stop + DWELL_STEPS, keyframes[-1]) if len(keyframes) > 1 else stop + DWELL_STEPS
        assert next_start == expected, (keyframes, next_start)


def peract_keyframes(velocities: np.ndarray, gripper: np.ndarray, delta: float = 0.1) -> list[int]:
    """PerAct's ``keypoint_discovery(demo, method='heuristic')``, transcribed (stop buffer 4)."""
    keyframes, buffer, length = [], 0, len(gripper)
    for i in range(length):
        same = i < length - 2 and (
            gripper[i] == gripper[i + 1] == gripper[i - 1] and gripper[i - 2] == gripper[i - 1]
        )
        small = np.allclose(velocities[i], 0, atol=delta)
        stopped = buffer <= 0 and small and i != length - 2 and same
        buffer = 4 if stopped else buffer - 1
        if i != 0 and (gripper[i] != gripper[i - 1] or i == length - 1 or stopped):
            keyframes.append(i)
    if len(keyframes) > 1 and keyframes[-1] - 1 == keyframes[-2]:
        keyframes.pop(-2)
    return keyframes


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 1)])
def test_peract_heuristic_finds_exactly_the_script_keyframes(seed, variation):
    """On a scripted episode PerAct's heuristic labels exactly ``run_script``'s keyframe steps."""
    env = load("meat_off_grill", seed=0, cameras=())  # its own: run_script keeps the variation it is given
    frames = []
    result = run_script(env, seed, variation, on_step=frames.append, on_reset=frames.append)
    assert result.success and not result.failure and result.frames == len(frames)
    velocities = np.array([step.observation["joint_velocities"] for step in frames])
    gripper = np.array([step.observation["gripper_open"][0] for step in frames])
    assert peract_keyframes(velocities, gripper) == result.keyframe_steps
    assert len(result.keyframe_steps) == 8


def test_an_unreachable_waypoint_raises(env):
    """A waypoint 2 m away raises MotionError naming the unreachable pose, before any step is taken."""
    recorder = Recorder(env)
    waypoint = Waypoint(np.array([2.0, 0.0, 1.0]), top_down_quaternion(0.0), True, True)
    with pytest.raises(MotionError, match=r"unreachable TCP pose \[") as error:
        recorder.controller.execute(waypoint)
    assert str(error.value)
    assert recorder.controller.frame == 0


def across_the_grill(recorder: Recorder) -> tuple[Waypoint, Waypoint, Waypoint]:
    """A start 19 cm to one side of the grill at 4.8 cm above the table, and the point as far on
    the other side: the straight line between them goes through the grill (top 8 cm)."""
    grill = recorder.env.physics.body_position("grill")
    quaternion = top_down_quaternion(np.pi / 2)
    start, goal = grill + [0.0, -0.19, 0.048], grill + [0.0, 0.19, 0.048]
    return (
        Waypoint(start, quaternion, True, False),
        Waypoint(goal, quaternion, True, False),
        Waypoint(goal, quaternion, True, True),
    )


def test_a_collision_aware_move_detours_over_the_grill(env):
    """Planned from beside the grill, the collision-aware move rises over it (to 15 cm above the
    line) while the ignore_collisions one stays on the straight line; executed, the detour never
    touches the grill and still comes to rest at the goal."""
    recorder = Recorder(env)
    start, aware, straight = across_the_grill(recorder)
    recorder.controller.execute(start)
    physics, planner = env.physics, recorder.controller.planner
    q_start, held = physics.joint_positions(), physics.grasped_bodies()
    straight_path = planner.plan(physics.data.ptr, q_start, straight, held)
    assert planner.collides(physics.data.ptr, straight_path, held)  # the premise: it goes through the grill
    line = [planner.kinematics.forward(q)[0] for q in straight_path]
    detour = [planner.kinematics.forward(q)[0] for q in planner.plan(physics.data.ptr, q_start, aware, held)]
    direction = (straight.position - start.position) / np.linalg.norm(straight.position - start.position)
    off_line = [np.linalg.norm(np.cross(p - start.position, direction)) for p in line]
    assert max(off_line) < 2e-3
    line_top, detour_top = max(p[2] for p in line), max(p[2] for p in detour)
    assert line_top < start.position[2] + 2e-3
    assert detour_top > line_top + 0.14
    grill = {physics.model.ptr.body("grill").id}
    touched = []
    recorder.checks.append(lambda: touched.append(physics.touching(physics.robot_body_ids, grill)))
    first = len(recorder.frames)
    keyframes = recorder.controller.execute(aware)
    assert len(touched) == len(recorder.frames) - first > 0 and not any(touched)
    heights = [frame["tcp_pose"][2] for frame in recorder.frames[first:]]
    assert max(heights) > line_top + 0.14
    assert len(keyframes) == 1 and recorder.tcp_errors(keyframes[0], aware)[0] < 3e-3


def test_waypoint_action_round_trip():
    """``Waypoint.action()`` is [x, y, z, qw, qx, qy, qz, gripper_open, ignore_collisions] and
    ``from_action`` inverts it, normalising the quaternion and thresholding the flags at 0.5."""
    quaternion = top_down_quaternion(0.3)
    for gripper_open, ignore in ((True, False), (False, True), (True, True), (False, False)):
        waypoint = Waypoint(np.array([0.1, -0.2, 0.9]), quaternion, gripper_open, ignore)
        action = waypoint.action()
        assert action.shape == (9,)
        expected = [0.1, -0.2, 0.9, *quaternion, float(gripper_open), float(ignore)]
        np.testing.assert_array_equal(action, expected)
        back = Waypoint.from_action(action)
        np.testing.assert_allclose(back.position, waypoint.position)
        np.testing.assert_allclose(back.quaternion, quaternion, atol=1e-12)
        assert (back.gripper_open, back.ignore_collisions) == (gripper_open, ignore)
        np.testing.assert_allclose(back.action(), action, atol=1e-12)
    noisy = Waypoint.from_action(np.array([0.1, -0.2, 0.9, *(2.5 * quaternion), 0.7, 0.2]))
    np.testing.assert_allclose(noisy.quaternion, quaternion, atol=1e-12)
    assert noisy.gripper_open and not noisy.ignore_collisions


def test_low_dim_state_layout(env):
    """``low_dim_state`` is [gripper_open, finger1, finger2, t] with t = 1 at keyframe 0, -1 at 24."""
    recorder = Recorder(env)
    task, physics = env.task, env.physics
    observation = recorder.frames[0]
    np.testing.assert_allclose(observation["low_dim_state"], [1.0, FINGER_OPEN, FINGER_OPEN, 1.0])
    np.testing.assert_array_equal(observation["low_dim_state"][:1], observation["gripper_open"])
    np.testing.assert_array_equal(observation["low_dim_state"][1:3], observation["finger_positions"])
    assert MAX_KEYFRAMES == 25
    for index, time in ((0, 1.0), (12, 0.0), (24, -1.0)):
        task.keyframe_index = index
        assert task.get_observation(physics)["low_dim_state"][3] == pytest.approx(time)
    task.keyframe_index = 0
    grasp = task.definition.waypoints(physics)[:2]
    for waypoint in grasp:
        recorder.controller.execute(waypoint)
    state = task.get_observation(physics)["low_dim_state"]
    assert state[0] == 0.0 and np.all(state[1:3] < FINGER_OPEN * 0.95)
    np.testing.assert_allclose(state[1:3], physics.finger_positions())
    assert physics.grasped_bodies() == {physics.model.ptr.body(task.definition.meat).id}
