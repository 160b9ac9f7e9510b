"""slide_block_to_color_target: determinism, variations, success test, push labels, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.constants import SCENE_BOUNDS
from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.tasks.slide_block import TARGETS

TASK = "slide_block_to_color_target"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the block."""
    panda.assert_deterministic(env, 3, 1)


def test_every_variation_builds_and_is_described(env, panda) -> None:
    """The 4 variations name their target's colour; the targets are coloured and inside the cube."""
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    firsts = set()
    for variation, (colour, rgb) in enumerate(TARGETS):
        definition, physics = panda.reset(env, variation, variation)
        firsts.add(panda.assert_described(env, variation, colour)[0])
        assert definition.colour == colour
        assert np.allclose(physics.model.ptr.geom(f"target_{colour}").rgba[:3], rgb)
        for name in ["block"] + [f"target_{c}" for c, _ in TARGETS]:
            assert np.all(physics.body_position(name) > low) and np.all(physics.body_position(name) < high)
    assert len(firsts) == len(TARGETS)


@pytest.mark.parametrize(("seed", "variation", "pushes"), [(0, 0, 1), (1, 3, 2)])
def test_success_only_at_the_scripted_end(env, panda, seed: int, variation: int, pushes: int) -> None:
    """False at reset, true after the pushes (labelled ignore_collisions), false on another square."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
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


def test_the_block_stops_with_the_finger(env, panda) -> None:
    """After the last push the block does not slide on: held still, it moves under 2 mm."""
    result, _ = panda.record(env, 5, 0)
    physics = env.physics
    end = physics.body_position("block")
    for _ in range(10):
        env.step(np.concatenate([physics.joint_positions(), [0.0]]))
    assert result.success
    assert np.linalg.norm(physics.body_position("block") - end) < 0.002
    assert env.task.definition.success(physics)
