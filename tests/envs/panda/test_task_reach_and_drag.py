"""reach_and_drag: determinism, variations and distractor colours, the layout's turn, the success
test (target only, on the table, the stick still held), and the keyframe heuristic on its demos."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.objects import place_free_body, rotate_z
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.reach_and_drag import (
    CUBE_HALF,
    DISTRACTOR_OFFSETS,
    DISTRACTOR_SHIFTS,
    STICK_HALF,
    TARGET_HALF,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "reach_and_drag"
SQUARES = ("target", "distractor0", "distractor1", "distractor2")


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the layout."""
    panda.assert_deterministic(env, 3, 7)


def test_every_variation_builds_is_described_and_coloured_as_the_fork(env, panda) -> None:
    """The 20 variations name RLBench's colours in order; the target takes the named colour and the
    distractors the fork's shifted ones, all different from it."""
    for variation, (colour, rgb) in enumerate(COLORS):
        definition, physics = panda.reset(env, variation, variation)
        panda.assert_described(env, variation, colour)
        assert definition.colour == colour
        model = physics.model.ptr
        assert np.allclose(model.geom("target").rgba[:3], rgb)
        for index, shift in enumerate(DISTRACTOR_SHIFTS):
            shifted = COLORS[(variation + shift) % len(COLORS)][1]
            assert np.allclose(model.geom(f"distractor{index}").rgba[:3], shifted)
            assert not np.allclose(shifted, rgb)


def test_the_layout_turns_all_the_way_round_inside_the_cube(env, panda) -> None:
    """As RLBench's default base rotation: turns near +-180 deg fill every quadrant; squares, cube
    and stick (every corner) stay inside RVT's cube, and the stick starts clear of the cube."""
    low, high = np.array(SCENE_BOUNDS[:2]), np.array(SCENE_BOUNDS[3:5])
    yaws = []
    for seed in range(200):
        definition, physics = panda.reset(env, seed, seed % len(COLORS))
        yaws.append(definition.yaw)
        corners = [physics.body_position(name)[:2] for name in SQUARES]
        margin = np.hypot(TARGET_HALF, TARGET_HALF)
        for centre in corners:
            assert np.all(centre - margin > low) and np.all(centre + margin < high)
        stick, yaw = physics.body_position("stick"), definition.yaw
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = stick + rotate_z(np.array([sx * STICK_HALF[0], sy * STICK_HALF[1], 0.0]), yaw)
                assert np.all(corner[:2] > low) and np.all(corner[:2] < high)
        gap = rotate_z(stick - physics.body_position("cube"), -yaw)
        assert gap[0] > CUBE_HALF + STICK_HALF[0] + 0.1
    assert min(yaws) < -np.pi + 0.05 and max(yaws) > np.pi - 0.05
    assert np.histogram(yaws, bins=4, range=(-np.pi, np.pi))[0].min() > 30


@pytest.mark.parametrize(("quadrant", "variation"), [(0, 0), (1, 5), (2, 12), (3, 19)])
def test_the_script_drags_the_cube_onto_the_target_at_turns_all_round(
    env, panda, quadrant: int, variation: int
) -> None:
    """The drag succeeds with the layout turned into each quadrant, PerAct's heuristic finds its
    keyframes, and (no NothingGrasped in the fork) it counts with the stick still in the hand."""
    seed = panda.first_seed_turned_into(env, quadrant, variation)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    physics = env.physics
    assert physics.model.ptr.body("stick").id in physics.grasped_bodies()
    # pre-grasp, grasp (+ the close), carry over, lower, drag: gripper closed from the grasp on
    assert result.keyframe_actions[:, 7].tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]


def put_cube(env, panda, square: str, offset=(0.0, 0.0), height: float = CUBE_HALF) -> bool:
    """Reset, put the cube at rest on ``square`` (its centre ``offset`` from the square's, layout
    frame, ``height`` above the table); whether the episode then counts."""
    definition, physics = panda.reset(env, 11, 4)
    centre = physics.body_position(square)
    position = centre + rotate_z(np.array([*offset, height]), definition.yaw)
    place_free_body(physics, "cube", position, definition.yaw)
    physics.forward()
    return definition.success(physics)


def test_success_only_on_the_target_on_the_table(env, panda) -> None:
    """False at reset; the cube on the target counts (off centre too), on a distractor it does not,
    nor just past the target's edge, nor held 5 cm over it."""
    definition, physics = panda.reset(env, 11, 4)
    assert not definition.success(physics)
    assert put_cube(env, panda, "target")
    assert put_cube(env, panda, "target", (TARGET_HALF - 0.005, -(TARGET_HALF - 0.005)))
    for index in range(len(DISTRACTOR_OFFSETS)):
        assert not put_cube(env, panda, f"distractor{index}")
    assert not put_cube(env, panda, "target", (TARGET_HALF + 0.005, 0.0))
    assert not put_cube(env, panda, "target", (0.0, TARGET_HALF + 0.005))
    assert not put_cube(env, panda, "target", height=CUBE_HALF + 0.05)
