"""stack_cups: determinism, variations and colours, the boundary's turn, the cups' nesting, the
success test (both other cups in the named one, released) and the keyframe heuristic."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.stack_cups import CUP_SPACING, CUPS, NEST_RISE, RIM_RADIUS
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "stack_cups"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene (places and the other cups' colours) and the whole scripted demo."""
    panda.assert_deterministic(env, 3, 9)


def test_variations_colour_cup2_and_describe_it(env, panda) -> None:
    """Variation i: cup2 takes colors[i], the other two colours other than it; the descriptions
    name it (all but RLBench's colour-free "odd cup out" phrasing)."""
    for variation, (colour, rgb) in enumerate(COLORS):
        _, physics = panda.reset(env, variation, variation)
        descriptions = env.task.definition.descriptions(variation)
        assert env.task.description == descriptions[0]
        assert sum(colour in text for text in descriptions) == len(descriptions) - 1
        model = physics.model.ptr
        assert np.allclose(model.geom("cup2_wall0").rgba[:3], rgb)
        for cup in ("cup1", "cup3"):
            assert not np.allclose(model.geom(f"{cup}_wall5").rgba[:3], rgb)


def test_the_boundary_turns_all_the_way_round_inside_the_cube(env, panda) -> None:
    """Turns near +-180 deg fill every quadrant; the cups stand upright inside RVT's cube,
    CUP_SPACING apart."""
    low, high = np.array(SCENE_BOUNDS[:2]), np.array(SCENE_BOUNDS[3:5])
    yaws = []
    for seed in range(200):
        definition, physics = panda.reset(env, seed, seed % len(COLORS))
        yaws.append(definition.yaw)
        centres = [physics.body_position(cup) for cup in CUPS]
        for index, centre in enumerate(centres):
            assert np.all(centre[:2] - RIM_RADIUS > low) and np.all(centre[:2] + RIM_RADIUS < high)
            assert np.allclose(physics.body_quaternion(CUPS[index]), [1.0, 0.0, 0.0, 0.0])
            for other in centres[index + 1 :]:
                assert np.linalg.norm(centre - other) >= CUP_SPACING - 1e-9
    assert min(yaws) < -np.pi + 0.1 and max(yaws) > np.pi - 0.1
    assert np.histogram(yaws, bins=4, range=(-np.pi, np.pi))[0].min() > 30


@pytest.mark.parametrize(("quadrant", "variation"), [(0, 0), (1, 8), (2, 13), (3, 19)])
def test_the_script_nests_both_cups(env, panda, quadrant: int, variation: int) -> None:
    """The script succeeds with the boundary turned into each quadrant and PerAct's heuristic finds
    its keyframes; cup1 rests one nesting step above cup2's bottom, cup3 one above cup1 (each step
    NEST_RISE, up to 5 mm higher where a released cup settles less deep)."""
    seed = panda.first_seed_turned_into(env, quadrant, variation)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    physics = env.physics
    heights = [physics.body_position(cup)[2] for cup in ("cup2", "cup1", "cup3")]
    for below, above in itertools.pairwise(heights):
        assert NEST_RISE - 0.003 < above - below < NEST_RISE + 0.005
    assert heights[0] == pytest.approx(TABLE_TOP_Z, abs=0.002)
    assert len(result.keyframe_steps) == 2 * 8  # per cup: 6 waypoints, 2 gripper changes


def nest(env, panda, cups: tuple[str, ...], base: str = "cup2") -> bool:
    """Reset, set ``cups`` one into the next starting in ``base`` and let them settle; whether the
    episode counts."""
    definition, physics = panda.reset(env, 4, 3)
    bottom = physics.body_position(base)
    for level, cup in enumerate(cups, start=1):
        place_free_body(physics, cup, bottom + [0.0, 0.0, level * NEST_RISE + 0.002])
    for _ in range(300):
        physics.step()
    return definition.success(physics)


def test_both_cups_must_be_in_the_named_one(env, panda) -> None:
    """Both other cups nested in cup2 count; one of them only does not, nor a stack on another base."""
    assert nest(env, panda, ("cup1", "cup3"))
    assert nest(env, panda, ("cup3", "cup1"))
    assert not nest(env, panda, ("cup1",))
    assert not nest(env, panda, ("cup2", "cup3"), base="cup1")


def test_not_successful_while_a_cup_is_held(env, panda) -> None:
    """NothingGrasped: the second cup held at its release point (both cups in cup2) is no success."""
    seed = panda.first_seed_turned_into(env, 2, 5)

    def held(waypoints):
        return [*waypoints[:10], dataclasses.replace(waypoints[10], gripper_open=False)]

    panda.run_waypoints(env, seed, 5, held)
    definition, physics = env.task.definition, env.physics
    assert all(definition.in_base(physics, cup) for cup in ("cup1", "cup3"))
    assert physics.model.ptr.body("cup3").id in physics.grasped_bodies()
    assert not definition.success(physics)
