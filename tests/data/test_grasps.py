"""Grasp events and their forward-kinematics poses."""

import itertools

import mujoco
import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.data import GripperKinematics, grasp_events
from aloha_gpa.data.chunk.generate import rollout_scripted
from aloha_gpa.data.chunk.grasps import CLOSE_THRESHOLD
from aloha_gpa.envs import EnvConfig
from aloha_gpa.envs.aloha.scripted import POLICIES
from aloha_gpa.geometry import rotation_6d


def test_events_are_open_to_closed_transitions_only():
    action = np.zeros((8, 14))
    action[:, 6] = [0.0, 0.2, 1.0, 0.9, 0.4, 0.0, 1.0, 0.1]  # starts closed: no event at 0
    action[:, 13] = 1.0  # never closes
    events = grasp_events(action)
    np.testing.assert_array_equal(events["left"], [4, 7])
    assert events["right"].size == 0


@pytest.mark.parametrize("task", envs.ALL_TASKS)
@pytest.mark.parametrize("hz", [50, 100])
def test_scripted_events_land_at_the_scripted_close(task, hz):
    """Recorded gripper actions lag the script by one step (ACT's layout: action t is the ee
    rollout's state at t), so the event is one step after the script's command crosses 0.5 --
    or two when the script lands exactly on 0.5 and round-off decides the side."""
    rollout = rollout_scripted(EnvConfig(task, control_hz=hz, physics="act2023"), 0)
    events = grasp_events(rollout.actions)
    observation = envs.load(task, mode="ee", control_hz=hz, cameras=(), seed=0).reset().observation
    policy = POLICIES[task](hz)
    policy.reset(observation)
    commands = np.array([policy() for _ in range(8 * hz)])
    for arm, column in (("left", 7), ("right", 15)):
        trajectory = policy.trajectories[arm]
        closing = [(a.t, b.t) for a, b in itertools.pairwise(trajectory) if a.gripper > b.gripper]
        crossing = np.flatnonzero(
            (commands[:-1, column] > CLOSE_THRESHOLD) & (commands[1:, column] <= CLOSE_THRESHOLD)
        )
        exactly_half = np.isclose(commands[crossing + 1, column], CLOSE_THRESHOLD, atol=1e-9)
        assert np.all((events[arm] == crossing + 2) | (exactly_half & (events[arm] == crossing + 3)))
        for event, (start, end) in zip(events[arm], closing, strict=True):
            assert start * hz < event <= end * hz + 1  # inside the scripted closing motion


def test_fk_pose_matches_the_simulator():
    rollout = rollout_scripted(EnvConfig("insertion", control_hz=50, physics="act2023"), 3)
    events = grasp_events(rollout.actions)
    env = envs.load("insertion", cameras=(), seed=3)
    time_step = env.reset()
    recorded_qpos, simulator = [], {}
    wanted = {int(s) for steps in events.values() for s in steps}
    for t, action in enumerate(rollout.actions):
        recorded_qpos.append(time_step.observation["qpos"])
        if t in wanted:
            simulator[t] = {arm: env.physics.gripper_pose(arm) for arm in ("left", "right")}
        time_step = env.step(action)
    poses = GripperKinematics().event_poses(np.array(recorded_qpos), events)
    for arm, steps in events.items():
        assert len(steps) == 1
        position, quat = simulator[int(steps[0])][arm]
        matrix = np.empty(9)
        mujoco.mju_quat2Mat(matrix, quat)
        np.testing.assert_allclose(poses[arm][0, :3], position, atol=1e-5)
        np.testing.assert_allclose(poses[arm][0, 3:], rotation_6d(matrix), atol=1e-5)
