"""turn_tap: determinism, variations, success test, the turned poses' joint 7, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.tasks.turn_tap import HANDLES
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "turn_tap"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the tap."""
    panda.assert_deterministic(env, 3, 1)


def test_every_variation_builds_and_is_described(env, panda) -> None:
    """Both variations name their handle, start unturned, and grasp their own side's lever; the tap
    stays inside the workspace cube."""
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    grasps = []
    for variation, handle in enumerate(HANDLES):
        panda.reset(env, 0, variation)
        assert env.task.variation == variation
        assert panda.assert_described(env, variation, handle)[0] == f"turn {handle} tap"
        assert all(env.physics.joint_value(f"tap_{name}_joint") == 0.0 for name in HANDLES)
        grasps.append(env.task.definition.waypoints(env.physics)[1].position)
        tap = env.physics.body_position("tap")
        assert np.all(tap >= low) and np.all(tap <= high)
    left, right = (grasp - env.physics.body_position("tap") for grasp in grasps)
    yaw = env.task.definition.yaw
    across = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # the tap's own +y: its left handle's side
    assert left @ across > 0.05 and right @ across < -0.05


def test_tap_turns_the_whole_circle_and_left_names_its_own_handle(env, panda) -> None:
    """The tap's yaw is uniform in +-180 deg (RLBench's base rotation), so its left handle is on the
    robot's right in some episodes; the script still grasps and turns the tap's own left handle."""
    yaws, robot_right = [], []
    for seed in range(40):
        definition, physics = panda.reset(env, seed, 0)
        yaws.append(definition.yaw)
        robot_right.append(physics.body_position("tap_left")[1] < physics.body_position("tap")[1])
    yaws = np.array(yaws)
    assert yaws.min() < -0.8 * np.pi and yaws.max() > 0.8 * np.pi
    assert 0.25 < np.mean(robot_right) < 0.75
    seed = robot_right.index(True)
    result, _ = panda.record(env, seed, 0)
    assert result.success and abs(env.physics.joint_value("tap_left_joint")) > 1.57


def test_turns_short_of_a_quarter_turn_do_not_count(env, panda) -> None:
    """Settled states: the named handle turned 70 deg (either way) is no success, 95 deg is."""
    definition, physics = panda.reset(env, 2, 1)
    for angle, counts in ((np.deg2rad(70), False), (-np.deg2rad(70), False), (np.deg2rad(95), True)):
        panda.set_joint(env, "tap_right_joint", angle)
        for _ in range(100):
            physics.step()
        assert abs(physics.joint_value("tap_right_joint") - angle) < 0.01  # the damped hinge stays
        assert definition.success(physics) is counts


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 1)])
def test_success_only_at_the_scripted_end(env, panda, seed: int, variation: int) -> None:
    """False at reset; true after the script (over 90 deg, its keyframes found by PerAct's heuristic,
    joint 7 inside its range); false when turned back under 1.57 rad or when only the other handle
    is turned; true when turned the other way."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    _, frames = panda.assert_heuristic_matches(env, seed, variation)
    assert np.abs(frames["joint_positions"][:, 6]).max() < 2.7
    assert physics.nothing_grasped()
    handle, other = HANDLES[variation], HANDLES[1 - variation]
    panda.set_joint(env, f"tap_{handle}_joint", 1.5)
    assert not definition.success(physics)
    panda.set_joint(env, f"tap_{handle}_joint", 0.0)
    panda.set_joint(env, f"tap_{other}_joint", 1.8)
    assert not definition.success(physics)
    panda.set_joint(env, f"tap_{handle}_joint", -1.6 if variation == 1 else 1.6)
    assert definition.success(physics)
