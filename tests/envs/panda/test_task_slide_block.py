"""slide_block_to_color_target: determinism, variations, the layout's turn, success test, push labels,
keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.objects import place_free_body, rotate_z
from aloha_gpa.envs.panda.tasks.slide_block import (
    BLOCK_HALF,
    SPACING,
    TARGET_HALF,
    TARGET_OFFSETS,
    TARGETS,
)
from aloha_gpa.geometry import SCENE_BOUNDS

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


def test_the_layout_turns_all_the_way_round_inside_the_cube(env, panda) -> None:
    """As RLBench's base rotation bounds: the turns drawn over many resets reach near +-180 deg and
    fill every quadrant; the layout turns as one piece and every square stays inside RVT's cube."""
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    margin = np.array([TARGET_HALF * np.sqrt(2)] * 2 + [0.0])  # a square's corners at any turn
    yaws = []
    for seed in range(300):
        definition, physics = panda.reset(env, seed, seed % len(TARGETS))
        yaws.append(definition.yaw)
        for colour, _ in TARGETS:
            offset = np.array([*TARGET_OFFSETS[colour], 0.0]) * SPACING
            expected = definition.start + rotate_z(offset, definition.yaw)
            centre = physics.body_position(f"target_{colour}")
            np.testing.assert_allclose(centre[:2], expected[:2], atol=1e-9)
            assert np.all(centre - margin > low) and np.all(centre + margin < high)
    assert min(yaws) < -np.pi + 0.05 and max(yaws) > np.pi - 0.05
    assert np.histogram(yaws, bins=4, range=(-np.pi, np.pi))[0].min() > 50


@pytest.mark.parametrize(("quadrant", "variation"), [(0, 1), (1, 2), (2, 3), (3, 0), (0, 3), (2, 1)])
def test_the_script_succeeds_at_turns_all_round(env, panda, quadrant: int, variation: int) -> None:
    """The pushes reach and succeed, and PerAct's heuristic finds their keyframes, with the layout
    turned into each quadrant (each variation at two turns, one- and two-push ones facing back)."""
    seed = panda.first_seed_turned_into(env, quadrant, variation)
    panda.assert_heuristic_matches(env, seed, variation)


def settle(physics, steps: int = 400) -> None:
    """Step the physics (the arm holding its home pose) until the block is at rest."""
    for _ in range(steps):
        physics.step()
        if np.abs(physics.data.ptr.joint("block_joint").qvel).max() < 1e-4:
            return
    raise AssertionError(f"the block did not come to rest in {steps} steps")


def set_block_down(env, panda, offset: np.ndarray, target: str | None = None) -> tuple[bool, np.ndarray]:
    """Reset a layout turned ~135 deg (variation 3, yellow), set the block on the table at
    ``offset`` (layout frame) from the centre of ``target`` (default: the named one) and let it
    settle; the success test then, and the block's settled offset (layout frame)."""
    panda.reset(env, panda.first_seed_turned_into(env, 3, 3), 3)
    definition, physics = env.task.definition, env.physics
    centre = definition.target_centres[target or definition.colour]
    position = centre + rotate_z(np.array([*offset, 0.0]), definition.yaw)
    place_free_body(physics, "block", position + [0.0, 0.0, BLOCK_HALF + 0.001], definition.yaw)
    physics.forward()
    settle(physics)
    settled = rotate_z(physics.body_position("block") - centre, -definition.yaw)
    return definition.success(physics), settled


@pytest.mark.parametrize("direction", [(1, 0), (-1, 0), (0, 1), (0, -1)])
def test_success_needs_the_block_centre_inside_the_square(env, panda, direction) -> None:
    """Settled on the table with its centre 5 mm outside the square's edge (the block still half
    over it) the block does not count; 5 mm inside it, it does."""
    for distance, counts in ((TARGET_HALF + 0.005, False), (TARGET_HALF - 0.005, True)):
        success, settled = set_block_down(env, panda, distance * np.array(direction))
        np.testing.assert_allclose(settled[:2], distance * np.array(direction), atol=1e-3)
        assert settled[2] == pytest.approx(BLOCK_HALF, abs=1e-3)
        assert success == counts


@pytest.mark.parametrize("other", ["green", "blue", "pink"])
def test_the_block_on_another_colour_does_not_count(env, panda, other: str) -> None:
    """Settled at the centre of another colour's square the block does not count; on the named
    (yellow) one it does."""
    assert not set_block_down(env, panda, np.zeros(2), other)[0]
    assert set_block_down(env, panda, np.zeros(2))[0]
