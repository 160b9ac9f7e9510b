"""meat_off_grill: determinism, variations, success test, and the keyframe heuristic on its demos."""

from __future__ import annotations

import pytest

TASK = "meat_off_grill"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the grill."""
    panda.assert_deterministic(env, 3, 0)


def test_every_variation_builds_and_is_described(env, panda) -> None:
    """Both variations build; their descriptions name their meat."""
    for variation, meat in enumerate(("chicken", "steak")):
        env.task.config = env.task.config.replace(variation=variation)
        env.reset()
        assert env.task.variation == variation
        panda.assert_described(env, variation, meat)


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 1)])
def test_success_only_at_the_scripted_end(env, panda, seed: int, variation: int) -> None:
    """False at reset, true after the script, false once the meat is moved back onto the grill."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    start = physics.body_position(definition.meat)
    panda.assert_heuristic_matches(env, seed, variation)
    joint = physics.model.ptr.joint(f"{definition.meat}_joint")
    physics.data.qpos[joint.qposadr[0] : joint.qposadr[0] + 3] = start
    physics.forward()
    assert not definition.success(physics)


def test_not_successful_while_the_meat_is_held(env, panda) -> None:
    """NothingGrasped: the meat above the side region but still in the fingers is no success."""
    # pre-grasp, grasp, lift, above the side region
    panda.run_waypoints(env, 2, 0, lambda waypoints: waypoints[:4])
    assert env.physics.grasped_bodies()
    assert not env.task.definition.success(env.physics)
