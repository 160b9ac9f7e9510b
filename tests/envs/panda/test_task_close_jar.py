"""close_jar: determinism, variations, the success region, and the keyframe heuristic on its demos."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.data.keyframes import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.constants import SCENE_BOUNDS
from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.close_jar import JAR_TOP, JARS, LID_HALF_HEIGHT

TASK = "close_jar"


@pytest.fixture(scope="module")
def env():
    return load(TASK, cameras=())


def _reset(env, seed: int, variation: int | None):
    env.task.random.seed(seed)
    env.task.config = env.task.config.replace(variation=variation)
    env.reset()
    return env.task.definition, env.physics


def _scene(env) -> np.ndarray:
    physics = env.physics
    return np.concatenate([physics.data.qpos, physics.data.xpos.ravel(), physics.model.ptr.geom_rgba.ravel()])


def _record(env, seed: int, variation: int):
    velocities, gripper = [], []

    def keep(time_step) -> None:
        velocities.append(time_step.observation["joint_velocities"])
        gripper.append(time_step.observation["gripper_open"][0])

    result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
    return result, np.array(velocities), np.array(gripper)


def test_same_seed_same_scene_and_demo(env) -> None:
    """A seed fixes the variation, the scene and the whole demo; another seed gives another scene."""
    _reset(env, 5, None)
    scene, variation = _scene(env), env.task.variation
    _reset(env, 5, None)
    assert np.array_equal(scene, _scene(env)) and env.task.variation == variation
    first, second = run_script(env, 5, variation), run_script(env, 5, variation)
    assert first.keyframe_steps == second.keyframe_steps
    assert np.array_equal(first.keyframe_actions, second.keyframe_actions)
    _reset(env, 6, variation)
    assert not np.array_equal(scene, _scene(env))


def test_every_variation_colours_the_target_jar_and_names_it(env) -> None:
    """20 variations: the target jar (jar v % 2) in colour v, the other jar another colour."""
    firsts = set()
    for variation, (colour, rgb) in enumerate(COLORS):
        definition, physics = _reset(env, variation, variation)
        assert definition.target == JARS[variation % 2]
        other = JARS[1 - variation % 2]
        np.testing.assert_allclose(physics.model.ptr.geom(f"{definition.target}_body").rgba[:3], rgb)
        assert not np.allclose(physics.model.ptr.geom(f"{other}_body").rgba[:3], rgb)
        descriptions = definition.descriptions(variation)
        assert len(descriptions) >= 3 and all(f"{colour} jar" in text for text in descriptions)
        assert env.task.description == descriptions[0]
        firsts.add(descriptions[0])
    assert len(firsts) == len(COLORS)


def test_objects_are_apart_and_inside_the_workspace(env) -> None:
    """Jars and lid never overlap (15 / 19 cm between centres) and stay inside RVT's cube."""
    for seed in range(20):
        _, physics = _reset(env, seed, 0)
        points = [physics.body_position(name) for name in (*JARS, "lid")]
        assert np.linalg.norm(points[0][:2] - points[1][:2]) >= 0.15
        assert min(np.linalg.norm(points[2][:2] - jar[:2]) for jar in points[:2]) >= 0.19
        for point in points:
            assert np.all(point >= SCENE_BOUNDS[:3]) and np.all(point <= SCENE_BOUNDS[3:])


@pytest.mark.parametrize(("seed", "variation"), [(0, 4), (1, 13)])
def test_success_only_with_the_lid_on_the_target_jar(env, seed: int, variation: int) -> None:
    """False at reset; true after the script, whose keyframes PerAct's heuristic finds; false with
    the lid on the other jar, or lifted 6 cm above the target jar's top."""
    definition, physics = _reset(env, seed, variation)
    assert not definition.success(physics)
    result, velocities, gripper = _record(env, seed, variation)
    assert result.success and definition.success(physics)
    assert len(result.keyframe_steps) == 8
    assert discover_keyframes(velocities, gripper) == result.keyframe_steps
    other = physics.body_position(JARS[1 - JARS.index(definition.target)])
    place_free_body(physics, "lid", np.array([*other[:2], JAR_TOP + LID_HALF_HEIGHT]))
    physics.forward()
    assert not definition.success(physics)
    target = physics.body_position(definition.target)
    place_free_body(physics, "lid", np.array([*target[:2], JAR_TOP + 0.06]))
    physics.forward()
    assert not definition.success(physics)
    place_free_body(physics, "lid", np.array([*target[:2], JAR_TOP + LID_HALF_HEIGHT]))
    physics.forward()
    assert definition.success(physics)
