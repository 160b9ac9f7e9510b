"""slide_block_to_color_target: determinism, variations, success test, push labels, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.data.keyframes import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.constants import SCENE_BOUNDS
from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.tasks.slide_block import TARGETS

TASK = "slide_block_to_color_target"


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
    velocities, gripper = [], []

    def keep(time_step) -> None:
        velocities.append(time_step.observation["joint_velocities"])
        gripper.append(time_step.observation["gripper_open"][0])

    result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
    return result, np.array(velocities), np.array(gripper)


def test_same_seed_same_scene_and_demo(env) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the block."""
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
    """The 4 variations name their target's colour; the targets are coloured and inside the cube."""
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    firsts = set()
    for variation, (colour, rgb) in enumerate(TARGETS):
        _reset(env, variation, variation)
        definition, physics = env.task.definition, env.physics
        descriptions = definition.descriptions(variation)
        assert len(descriptions) >= 3 and all(colour in text for text in descriptions)
        assert env.task.description == descriptions[0]
        firsts.add(descriptions[0])
        assert definition.colour == colour
        assert np.allclose(physics.model.ptr.geom(f"target_{colour}").rgba[:3], rgb)
        for name in ["block"] + [f"target_{c}" for c, _ in TARGETS]:
            assert np.all(physics.body_position(name) > low) and np.all(physics.body_position(name) < high)
    assert len(firsts) == len(TARGETS)


@pytest.mark.parametrize(("seed", "variation", "pushes"), [(0, 0, 1), (1, 3, 2)])
def test_success_only_at_the_scripted_end(env, seed: int, variation: int, pushes: int) -> None:
    """False at reset, true after the pushes (labelled ignore_collisions), false on another square."""
    _reset(env, seed, variation)
    definition, physics = env.task.definition, env.physics
    assert not definition.success(physics)
    result, velocities, gripper = _record(env, seed, variation)
    assert result.success and definition.success(physics)
    assert discover_keyframes(velocities, gripper) == result.keyframe_steps
    # 2 waypoints per push (behind the block, the push) and a rise between pushes; pushes ignore collisions
    expected = [0.0, 1.0] if pushes == 1 else [0.0, 1.0, 1.0, 0.0, 1.0]
    assert result.keyframe_actions[:, 8].tolist() == expected
    assert not result.keyframe_actions[:, 7].any()  # the gripper stays closed
    other = "pink" if definition.colour != "pink" else "green"
    block = physics.body_position("block")
    place_free_body(
        physics, "block", np.array([*definition.target_centres[other][:2], block[2]]), definition.yaw
    )
    physics.forward()
    assert not definition.success(physics)


def test_the_block_stops_with_the_finger(env) -> None:
    """After the last push the block does not slide on: held still, it moves under 2 mm."""
    result, *_ = _record(env, 5, 0)
    physics = env.physics
    end = physics.body_position("block")
    for _ in range(10):
        env.step(np.concatenate([physics.joint_positions(), [0.0]]))
    assert result.success
    assert np.linalg.norm(physics.body_position("block") - end) < 0.002
    assert env.task.definition.success(physics)
