"""meat_off_grill: determinism, variations, success test, and the keyframe heuristic on its demos."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.data.keyframes import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.motion import MotionController
from aloha_gpa.envs.panda.scripted import run_script

TASK = "meat_off_grill"


@pytest.fixture(scope="module")
def env():
    return load(TASK, cameras=())


def _scene(env) -> np.ndarray:
    return np.concatenate([env.physics.data.qpos.copy(), env.physics.model.ptr.body_pos.ravel()])


def _record(env, seed: int, variation: int):
    velocities, gripper = [], []

    def keep(time_step) -> None:
        velocities.append(time_step.observation["joint_velocities"])
        gripper.append(time_step.observation["gripper_open"][0])

    result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
    return result, np.array(velocities), np.array(gripper)


def test_same_seed_same_scene_and_demo(env) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the grill."""
    first, *_ = _record(env, 3, 0)
    env.task.random.seed(3)
    env.task.config = env.task.config.replace(variation=0)
    env.reset()
    scene_a = _scene(env)
    second, *_ = _record(env, 3, 0)
    env.task.random.seed(3)
    env.reset()
    assert np.array_equal(scene_a, _scene(env))
    assert first.keyframe_steps == second.keyframe_steps
    assert np.array_equal(first.keyframe_actions, second.keyframe_actions)
    env.task.random.seed(4)
    env.reset()
    assert not np.array_equal(scene_a, _scene(env))


def test_every_variation_builds_and_is_described(env) -> None:
    """Both variations build; their descriptions name their meat."""
    for variation, meat in enumerate(("chicken", "steak")):
        env.task.config = env.task.config.replace(variation=variation)
        env.reset()
        assert env.task.variation == variation
        descriptions = env.task.definition.descriptions(variation)
        assert len(descriptions) >= 3 and all(meat in text for text in descriptions)
        assert env.task.description == descriptions[0]


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 1)])
def test_success_only_at_the_scripted_end(env, seed: int, variation: int) -> None:
    """False at reset, true after the script, false once the meat is moved back onto the grill."""
    env.task.random.seed(seed)
    env.task.config = env.task.config.replace(variation=variation)
    env.reset()
    definition, physics = env.task.definition, env.physics
    assert not definition.success(physics)
    start = physics.body_position(definition.meat)
    result, velocities, gripper = _record(env, seed, variation)
    assert result.success and definition.success(physics)
    assert discover_keyframes(velocities, gripper) == result.keyframe_steps
    joint = physics.model.ptr.joint(f"{definition.meat}_joint")
    physics.data.qpos[joint.qposadr[0] : joint.qposadr[0] + 3] = start
    physics.forward()
    assert not definition.success(physics)


def test_not_successful_while_the_meat_is_held(env) -> None:
    """NothingGrasped: the meat above the side region but still in the fingers is no success."""
    env.task.random.seed(2)
    env.task.config = env.task.config.replace(variation=0)
    controller = MotionController(env)
    controller.reset(env.reset())
    waypoints = env.task.definition.waypoints(env.physics)
    for waypoint in waypoints[:4]:  # pre-grasp, grasp, lift, above the side region
        controller.execute(waypoint)
    assert env.physics.grasped_bodies()
    assert not env.task.definition.success(env.physics)
