"""meat_off_grill: determinism, variations, the layout's turn, success test and NothingGrasped, and
the keyframe heuristic on its demos."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import MotionController
from aloha_gpa.envs.panda.objects import place_free_body, rotate_z
from aloha_gpa.envs.panda.tasks.meat_off_grill import (
    CHICKEN_RADIUS,
    GRILL_HALF,
    MEAT_OFFSETS,
    MEATS,
    SIDE_HALF,
    SIDE_OFFSET,
    STEAK_HALF,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "meat_off_grill"
RESTING_HEIGHT = {"chicken": CHICKEN_RADIUS, "steak": STEAK_HALF[2]}
"""Each meat's centre above what it lies on."""
HELD_HEIGHT = 0.035
"""m: the TCP (and the held meat's centre) above the table, low enough to count as in the region."""
REST_SPEED = 5e-3
"""m/s and rad/s: a meat slower than this is at rest (the capsule creeps at ~3e-3 rad/s, 0.06 mm/s,
on MuJoCo's soft contacts)."""


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the grill."""
    panda.assert_deterministic(env, 3, 0)


def test_every_variation_builds_and_is_described(env, panda) -> None:
    """Both variations build; their descriptions name their meat."""
    for variation, meat in enumerate(MEATS):
        env.task.begin_episode(variation=variation)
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


def test_the_layout_turns_all_the_way_round_inside_the_cube(env, panda) -> None:
    """As RLBench's base rotation bounds: the turns drawn over many resets reach near +-180 deg and
    fill every quadrant; grill, meats and side region turn as one piece, inside RVT's cube."""
    low, high = np.array(SCENE_BOUNDS[:2]), np.array(SCENE_BOUNDS[3:5])
    yaws = []
    for seed in range(300):
        definition, physics = panda.reset(env, seed, seed % len(MEATS))
        yaws.append(definition.yaw)
        grill = physics.body_position("grill")
        np.testing.assert_allclose(definition.side_centre, grill + rotate_z(SIDE_OFFSET, definition.yaw))
        for meat in MEATS:
            expected = grill + rotate_z(MEAT_OFFSETS[meat], definition.yaw)
            np.testing.assert_allclose(physics.body_position(meat)[:2], expected[:2], atol=1e-9)
        for body, half in (("grill", GRILL_HALF[:2]), ("grill_side", SIDE_HALF)):
            centre, margin = physics.body_position(body)[:2], np.hypot(*half)  # corners at any turn
            assert np.all(centre - margin > low) and np.all(centre + margin < high)
    assert min(yaws) < -np.pi + 0.05 and max(yaws) > np.pi - 0.05
    assert np.histogram(yaws, bins=4, range=(-np.pi, np.pi))[0].min() > 50


@pytest.mark.parametrize(("quadrant", "variation"), [(0, 0), (1, 1), (2, 0), (3, 1), (0, 1), (2, 1)])
def test_the_script_succeeds_at_turns_all_round(env, panda, quadrant: int, variation: int) -> None:
    """The grasp and the place reach and succeed, and PerAct's heuristic finds their keyframes,
    with the layout turned into each quadrant."""
    seed = panda.first_seed_turned_into(env, quadrant, variation)
    panda.assert_heuristic_matches(env, seed, variation)


def settle(physics, body: str, steps: int = 500) -> None:
    """Step the physics (the arm holding its pose) until ``body`` is at rest."""
    for _ in range(steps):
        physics.step()
        if np.abs(physics.data.ptr.joint(f"{body}_joint").qvel).max() < REST_SPEED:
            return
    raise AssertionError(f"{body} did not come to rest in {steps} steps")


def in_the_region(definition, physics, meat: str) -> bool:
    """The success test's geometry alone: ``meat``'s centre over the side region, under 5 cm up."""
    offset = rotate_z(physics.body_position(meat) - definition.side_centre, -definition.yaw)
    return bool(abs(offset[0]) < SIDE_HALF[0] and abs(offset[1]) < SIDE_HALF[1] and offset[2] < 0.05)


def set_down_in_the_region(env, panda, meat: str, variation: int) -> bool:
    """Reset a layout turned into [90, 180) deg, set ``meat`` down on the table in the side region,
    off its centre, and let it settle; whether the episode's meat (of ``variation``) then counts."""
    definition, physics = panda.reset(env, panda.first_seed_turned_into(env, 3, variation), variation)
    position = definition.side_centre + rotate_z(np.array([0.04, -0.03, 0.0]), definition.yaw)
    position[2] = TABLE_TOP_Z + RESTING_HEIGHT[meat] + 0.001
    place_free_body(physics, meat, position, definition.yaw + 0.3)
    physics.forward()
    settle(physics, meat)
    assert in_the_region(definition, physics, meat) and physics.nothing_grasped()
    return definition.success(physics)


@pytest.mark.parametrize("variation", [0, 1])
def test_the_named_meat_set_down_in_the_region_counts(env, panda, variation: int) -> None:
    """At rest in the side region, nothing held: the named meat counts, the other one does not."""
    named, other = MEATS[variation], MEATS[1 - variation]
    assert set_down_in_the_region(env, panda, named, variation)
    assert not set_down_in_the_region(env, panda, other, variation)


@pytest.mark.parametrize("variation", [0, 1])
def test_the_meat_on_the_grill_does_not_count(env, panda, variation: int) -> None:
    """Left to settle on the grill (the reset's state), the named meat does not count."""
    definition, physics = panda.reset(env, panda.first_seed_turned_into(env, 1, variation), variation)
    settle(physics, definition.meat)
    assert physics.body_position(definition.meat)[2] > TABLE_TOP_Z + 2 * GRILL_HALF[2]
    assert not definition.success(physics)


def test_not_successful_while_the_meat_is_held(env, panda) -> None:
    """NothingGrasped: the chicken held 3.5 cm over the side region (inside it as the success test
    measures) is no success; released there and at rest, it is."""
    seed = panda.first_seed_turned_into(env, 0, 0)

    def held_low(waypoints):  # pre-grasp, grasp, lift, above the region, down to it without the release
        low = env.task.definition.side_centre + [0.0, 0.0, HELD_HEIGHT]
        return [*waypoints[:4], dataclasses.replace(waypoints[4], position=low, gripper_open=False)]

    panda.run_waypoints(env, seed, 0, held_low)
    definition, physics = env.task.definition, env.physics
    assert physics.model.ptr.body("chicken").id in physics.grasped_bodies()
    assert in_the_region(definition, physics, "chicken") and not definition.success(physics)
    controller = MotionController(env)
    controller.reset()
    release = held_low(definition.waypoints(physics))[-1]
    controller.execute(dataclasses.replace(release, gripper_open=True))
    controller.execute(dataclasses.replace(release, position=release.position + [0.0, 0.0, 0.1]))
    settle(physics, "chicken")
    assert definition.success(physics)
