"""open_drawer: determinism, variations, success test, reach-aware sampling, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.data.keyframes import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.constants import SCENE_BOUNDS
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.tasks.open_drawer import DRAWERS, MIN_TURN, YAW_RANGE

TASK = "open_drawer"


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


def _set_drawer(env, drawer: str, opening: float) -> None:
    joint = env.physics.model.ptr.joint(f"drawer_{drawer}_joint")
    env.physics.data.qpos[joint.qposadr[0]] = opening
    env.physics.forward()


def test_same_seed_same_scene_and_demo(env) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the cabinet."""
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
    """The three variations name their drawer, start closed and differ in their handle's height."""
    heights = []
    for variation, drawer in enumerate(DRAWERS):
        _reset(env, 0, variation)
        assert env.task.variation == variation
        descriptions = env.task.definition.descriptions(variation)
        assert len(descriptions) >= 3 and all(drawer in text for text in descriptions)
        assert env.task.description == descriptions[0] == f"open the {drawer} drawer"
        assert all(env.physics.joint_value(f"drawer_{name}_joint") == 0.0 for name in DRAWERS)
        heights.append(env.task.definition.waypoints(env.physics)[1].position[2])
    assert heights == sorted(heights) and min(np.diff(heights)) > 0.1


def test_cabinet_inside_the_cube_and_turned_off_the_blind_band(env) -> None:
    """Every cabinet geom lies inside the workspace cube; the yaw keeps clear of the band the arm
    cannot reach with a horizontal hand (around half the handles' bearing)."""
    model, data = env.physics.model.ptr, env.physics.data.ptr
    geoms = [g for g in range(model.ngeom) if model.geom(g).name.startswith(("cabinet_", "drawer_"))]
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    for seed in range(8):
        _reset(env, seed, seed % 3)
        definition = env.task.definition
        assert abs(definition.yaw) <= YAW_RANGE
        assert abs(definition.yaw - definition.bearing / 2) >= MIN_TURN - 1e-9
        for geom in geoms:
            extent = np.abs(data.geom_xmat[geom].reshape(3, 3)) @ model.geom_size[geom]
            assert np.all(data.geom_xpos[geom] - extent >= low) and np.all(
                data.geom_xpos[geom] + extent <= high
            )


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 2)])
def test_success_only_at_the_scripted_end(env, seed: int, variation: int) -> None:
    """False at reset; true after the script (its keyframes found by PerAct's heuristic); false once
    the drawer is pushed back under 0.15 m, or when another drawer is the one open."""
    _reset(env, seed, variation)
    definition, physics = env.task.definition, env.physics
    assert not definition.success(physics)
    result, velocities, gripper = _record(env, seed, variation)
    assert result.success and definition.success(physics)
    assert discover_keyframes(velocities, gripper) == result.keyframe_steps
    drawer = DRAWERS[variation]
    _set_drawer(env, drawer, 0.14)
    assert not definition.success(physics)
    _set_drawer(env, drawer, 0.0)
    _set_drawer(env, DRAWERS[(variation + 1) % 3], 0.2)
    assert not definition.success(physics)
