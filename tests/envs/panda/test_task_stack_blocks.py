"""stack_blocks: determinism, the 60 variations, success and NothingGrasped, and the keyframe heuristic."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from aloha_gpa.envs.panda.constants import MAX_KEYFRAMES, TABLE_TOP_Z
from aloha_gpa.envs.panda.objects import place_free_body, rotate_z
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.stack_blocks import (
    BLOCK_HALF,
    BLOCK_SPACING,
    DISTRACTORS,
    MARKER_HALF,
    STACK_SPACING,
    TARGETS,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "stack_blocks"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the variation, the scene and the whole demo; another seed gives another scene."""
    panda.assert_deterministic(env, 7, demo_variation=3)


def test_variations_map_the_index_as_rlbench(env, panda) -> None:
    """Variation v: 2 + v % 3 blocks of colour v // 3; the 4 targets in it, the 4 distractors not."""
    firsts = set()
    for variation in range(60):
        definition, physics = panda.reset(env, variation, variation)
        (colour, rgb), count = COLORS[variation // 3], 2 + variation % 3
        assert definition.count == count
        for name in TARGETS:
            np.testing.assert_allclose(physics.model.ptr.geom(name).rgba[:3], rgb)
        for name in DISTRACTORS:
            assert not np.allclose(physics.model.ptr.geom(name).rgba[:3], rgb)
        firsts.add(panda.assert_described(env, variation, f"{count} ", colour)[0])
    assert len(firsts) == 60


def test_blocks_are_apart_and_inside_the_workspace(env, panda) -> None:
    """Blocks 12 cm apart, 17 cm from the marker, resting on the table inside RVT's cube."""
    for seed in range(20):
        definition, physics = panda.reset(env, seed, 2)
        points = [physics.body_position(name) for name in TARGETS + DISTRACTORS]
        for a, b in itertools.combinations(points, 2):
            assert np.linalg.norm(a[:2] - b[:2]) >= BLOCK_SPACING
        for point in points:
            assert np.linalg.norm(point[:2] - definition.stack) >= STACK_SPACING
            assert point[2] == pytest.approx(TABLE_TOP_Z + BLOCK_HALF)
            assert np.all(point >= SCENE_BOUNDS[:3]) and np.all(point <= SCENE_BOUNDS[3:])


@pytest.mark.parametrize(("seed", "variation"), [(0, 2), (1, 30)])
def test_success_only_with_n_blocks_stacked(env, panda, seed: int, variation: int) -> None:
    """False at reset; true after the script (6 N + 1 keyframes, 25 for 4 blocks, as PerAct's
    heuristic finds them); false once the top block is set down beside the stack."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics) and definition.stacked(physics) == 0
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    assert len(result.keyframe_steps) == 6 * definition.count + 1 <= MAX_KEYFRAMES
    top = max(TARGETS, key=lambda name: physics.body_position(name)[2])
    place_free_body(physics, top, np.array([*(definition.stack + [0.1, 0.0]), TABLE_TOP_Z + BLOCK_HALF]))
    physics.forward()
    assert definition.stacked(physics) == definition.count - 1
    assert not definition.success(physics)


def test_not_successful_while_the_top_block_is_held(env, monkeypatch) -> None:
    """NothingGrasped: N blocks in the region but the last still in the fingers is no success."""
    definition = env.task.definition
    script = definition.waypoints

    def holding(physics):  # the script up to the last block's place, without its release
        waypoints = script(physics)[:-1]
        return [*waypoints[:-1], dataclasses.replace(waypoints[-1], gripper_open=False)]

    monkeypatch.setattr(definition, "waypoints", holding)
    result = run_script(env, 4, variation=0)
    physics = env.physics
    assert not result.failure and definition.stacked(physics) == definition.count == 2
    assert physics.grasped_bodies() and not definition.success(physics)


SETTLE_STEPS = 300
"""Physics steps (0.6 s) for blocks set down by a test to come to rest."""


def _arrange(env, panda, variation: int, places: dict[str, tuple[float, float, int]]):
    """Reset, then set ``places`` (block -> (x, y) on the marker's axes, in block sides from its
    centre, and the level: 0 on the table); every other block moved far off; settle."""
    definition, physics = panda.reset(env, 3, variation)
    for index, name in enumerate(TARGETS + DISTRACTORS):
        if name not in places:  # out of the way: a row along the table's far side
            far = np.array([0.55, -0.4 + 0.11 * index, TABLE_TOP_Z + BLOCK_HALF])
            place_free_body(physics, name, far)
    for name, (x, y, level) in places.items():
        offset = rotate_z(2 * BLOCK_HALF * np.array([x, y, 0.0]), definition.stack_yaw)
        position = np.array([*definition.stack, TABLE_TOP_Z + (2 * level + 1) * BLOCK_HALF + 0.001])
        place_free_body(physics, name, position + offset, definition.stack_yaw)
    physics.forward()
    for _ in range(SETTLE_STEPS):
        physics.step()
    return definition, physics


@pytest.mark.parametrize(
    ("variation", "places", "counted"),
    [
        (
            2,
            {
                TARGETS[0]: (-0.5, -0.5, 0),
                TARGETS[1]: (0.5, -0.5, 0),
                TARGETS[2]: (-0.5, 0.5, 0),
                TARGETS[3]: (0.5, 0.5, 0),
            },
            1,
        ),  # 2x2 flat on the marker: no stack
        (0, {TARGETS[0]: (-0.5, 0.0, 0), TARGETS[1]: (0.5, 0.0, 0)}, 1),  # side by side
        (0, {TARGETS[0]: (0.0, 0.0, 0), TARGETS[1]: (0.0, 0.0, 1)}, 2),  # a stack of 2
        (0, {TARGETS[0]: (0.0, 0.0, 0), TARGETS[1]: (0.6, 0.0, 1)}, 1),  # overhanging over half a block
        (1, {TARGETS[0]: (0.0, 0.0, 0), DISTRACTORS[0]: (0.0, 0.0, 1), TARGETS[1]: (0.0, 0.0, 2)}, 2),
        (1, {TARGETS[0]: (0.0, 0.0, 0), TARGETS[1]: (0.0, 0.0, 1), TARGETS[2]: (0.0, 0.0, 2)}, 3),
    ],
)
def test_only_a_stack_counts(env, panda, variation: int, places: dict, counted: int) -> None:
    """Settled states: blocks flat on the marker (RLBench's sensor would count them) or overhanging
    count once; a stack counts its target blocks, through a distractor level too."""
    definition, physics = _arrange(env, panda, variation, places)
    assert definition.stacked(physics) == counted
    assert definition.success(physics) == (counted >= definition.count)


def test_a_stack_beside_the_marker_does_not_count(env, panda) -> None:
    """Two target blocks stacked just off the marker (centres outside its square) are no stack."""
    side = (MARKER_HALF + BLOCK_HALF) / (2 * BLOCK_HALF)
    definition, physics = _arrange(env, panda, 0, {TARGETS[0]: (side, 0.0, 0), TARGETS[1]: (side, 0.0, 1)})
    assert definition.stacked(physics) == 0 and not definition.success(physics)


def test_marker_and_blocks_turn_the_whole_circle(env, panda) -> None:
    """The marker and every block are turned uniformly in +-180 deg (RLBench's base and spawn turns)."""
    marker, blocks = [], []
    for seed in range(30):
        definition, physics = panda.reset(env, seed, 0)
        marker.append(definition.stack_yaw)
        for name in TARGETS + DISTRACTORS:
            w, _, _, z = physics.body_quaternion(name)
            blocks.append(2.0 * np.arctan2(z, w))
    for yaws in (np.array(marker), np.array(blocks)):
        assert yaws.min() < -0.8 * np.pi and yaws.max() > 0.8 * np.pi
