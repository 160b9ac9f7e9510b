"""turn_tap: determinism, variations, success test, the turned poses' joint 7, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.data.keyframes import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.constants import SCENE_BOUNDS
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.tasks.turn_tap import HANDLES

TASK = "turn_tap"


@pytest.fixture(scope="module")
def env():
    return load(TASK, cameras=())


def _scene(env) -> np.ndarray:
    return np.concatenate([env.physics.data.qpos.copy(), env.physics.model.ptr.body_pos.ravel()])


def _reset(env, seed: int, variation: int) -> None:
    env.task.random.seed(seed)
    env.task.config = env.task.config.replace(variation=variation)
    env.reset()


def _record(env, seed: int, variation: int):
    velocities, gripper, joints = [], [], []

    def keep(time_step) -> None:
        velocities.append(time_step.observation["joint_velocities"])
        gripper.append(time_step.observation["gripper_open"][0])
        joints.append(time_step.observation["joint_positions"])

    result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
    return result, np.array(velocities), np.array(gripper), np.array(joints)


def _set_handle(env, handle: str, angle: float) -> None:
    joint = env.physics.model.ptr.joint(f"tap_{handle}_joint")
    env.physics.data.qpos[joint.qposadr[0]] = angle
    env.physics.forward()


def test_same_seed_same_scene_and_demo(env) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the tap."""
    first, *_ = _record(env, 3, 1)
    _reset(env, 3, 1)
    scene_a = _scene(env)
    second, *_ = _record(env, 3, 1)
    _reset(env, 3, 1)
    assert np.array_equal(scene_a, _scene(env))
    assert first.keyframe_steps == second.keyframe_steps
    assert np.array_equal(first.keyframe_actions, second.keyframe_actions)
    _reset(env, 4, 1)
    assert not np.array_equal(scene_a, _scene(env))


def test_every_variation_builds_and_is_described(env) -> None:
    """Both variations name their handle, start unturned, and grasp their own side's lever; the tap
    stays inside the workspace cube."""
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    grasps = []
    for variation, handle in enumerate(HANDLES):
        _reset(env, 0, variation)
        assert env.task.variation == variation
        descriptions = env.task.definition.descriptions(variation)
        assert len(descriptions) >= 3 and all(handle in text for text in descriptions)
        assert env.task.description == descriptions[0] == f"turn {handle} tap"
        assert all(env.physics.joint_value(f"tap_{name}_joint") == 0.0 for name in HANDLES)
        grasps.append(env.task.definition.waypoints(env.physics)[1].position)
        tap = env.physics.body_position("tap")
        assert np.all(tap >= low) and np.all(tap <= high)
    left, right = (grasp - env.physics.body_position("tap") for grasp in grasps)
    yaw = env.task.definition.yaw
    across = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # the tap's +y: the robot's left
    assert left @ across > 0.05 and right @ across < -0.05


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 1)])
def test_success_only_at_the_scripted_end(env, seed: int, variation: int) -> None:
    """False at reset; true after the script (over 90 deg, its keyframes found by PerAct's heuristic,
    joint 7 inside its range); false when turned back under 1.57 rad or when only the other handle
    is turned; true when turned the other way."""
    _reset(env, seed, variation)
    definition, physics = env.task.definition, env.physics
    assert not definition.success(physics)
    result, velocities, gripper, joints = _record(env, seed, variation)
    assert result.success and definition.success(physics)
    assert discover_keyframes(velocities, gripper) == result.keyframe_steps
    assert np.abs(joints[:, 6]).max() < 2.7
    assert physics.nothing_grasped()
    handle, other = HANDLES[variation], HANDLES[1 - variation]
    _set_handle(env, handle, 1.5)
    assert not definition.success(physics)
    _set_handle(env, handle, 0.0)
    _set_handle(env, other, 1.8)
    assert not definition.success(physics)
    _set_handle(env, handle, -1.6 if variation == 1 else 1.6)
    assert definition.success(physics)
