"""light_bulb_in: determinism, variations and holder colours, the layout's turn, the screw's
clockwise half turn, the success test (the named bulb seated, released) and the keyframe heuristic."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aloha_gpa.envs.panda.motion import MotionController
from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.light_bulb_in import (
    BULB_BASE_HALF,
    HOLDER_SPACING,
    RING_INNER,
    RING_WALL,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "light_bulb_in"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene (the holders' places and the other holder's colour) and the demo."""
    panda.assert_deterministic(env, 3, 6)


def test_variations_colour_the_named_holder_and_pick_its_bulb(env, panda) -> None:
    """Variation i: holder i % 2 takes colors[i], the other holder another colour; the bulb to move is
    holder i % 2's; the descriptions name the colour."""
    for variation, (colour, rgb) in enumerate(COLORS):
        definition, physics = panda.reset(env, variation, variation)
        panda.assert_described(env, variation, colour)
        model = physics.model.ptr
        target, other = f"holder{variation % 2}", f"holder{1 - variation % 2}"
        assert definition.bulb == f"bulb{variation % 2}"
        assert np.allclose(model.geom(target).rgba[:3], rgb)
        assert not np.allclose(model.geom(other).rgba[:3], rgb)
        assert np.allclose(model.geom(f"{target}_wall3").rgba[:3], rgb)


def test_the_layout_turns_all_the_way_round_inside_the_cube(env, panda) -> None:
    """Turns near +-180 deg fill every quadrant; lamp and holders stay inside RVT's cube, the holders
    at least HOLDER_SPACING apart with each bulb standing in its holder."""
    low, high = np.array(SCENE_BOUNDS[:2]), np.array(SCENE_BOUNDS[3:5])
    yaws = []
    for seed in range(200):
        definition, physics = panda.reset(env, seed, seed % len(COLORS))
        yaws.append(definition.yaw)
        holders = [physics.body_position(f"holder{index}") for index in range(2)]
        assert np.linalg.norm(holders[0] - holders[1]) >= HOLDER_SPACING - 1e-9
        for index, centre in enumerate([*holders, physics.body_position("lamp")]):
            assert np.all(centre[:2] - 0.05 > low) and np.all(centre[:2] + 0.05 < high)
            if index < 2:
                assert np.allclose(physics.body_position(f"bulb{index}")[:2], centre[:2])
    assert min(yaws) < -np.pi + 0.05 and max(yaws) > np.pi - 0.05
    assert np.histogram(yaws, bins=4, range=(-np.pi, np.pi))[0].min() > 30


def bulb_yaw(physics, bulb: str) -> float:
    """The bulb's turn about world z (it stays upright)."""
    w, x, y, z = physics.body_quaternion(bulb)
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


@pytest.mark.parametrize(("quadrant", "variation"), [(0, 0), (1, 7), (2, 12), (3, 19)])
def test_the_script_screws_the_bulb_in_clockwise(env, panda, quadrant: int, variation: int) -> None:
    """The script succeeds with the layout turned into each quadrant, PerAct's heuristic finds its
    keyframes, and the bulb ends seated, turned half a turn clockwise (seen from above)."""
    seed = panda.first_seed_turned_into(env, quadrant, variation)
    definition, physics = panda.reset(env, seed, variation)
    start = bulb_yaw(physics, definition.bulb)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    turned = (bulb_yaw(physics, definition.bulb) - start + np.pi) % (2 * np.pi) - np.pi
    assert abs(abs(turned) - np.pi) < 0.2  # half a turn (+-pi are the same pose)
    assert definition.seated(physics, definition.bulb) and physics.nothing_grasped()
    # above, grasp (+ close), lift, over the socket, two turns, the second releasing (+ open), lift
    assert len(result.keyframe_steps) == 9


def seat(env, panda, bulb: str, offset=(0.0, 0.0), lift: float = 0.0, variation: int = 2) -> bool:
    """Reset, put ``bulb`` upright in the socket (its axis ``offset`` from the socket's, its bottom
    ``lift`` above the floor); whether the episode counts."""
    definition, physics = panda.reset(env, 5, variation)
    position = definition.socket_floor() + [*offset, BULB_BASE_HALF + lift + 0.0005]
    place_free_body(physics, bulb, position)
    physics.forward()
    return definition.success(physics)


def test_only_the_named_bulb_seated_in_the_socket_counts(env, panda) -> None:
    """The named bulb seated counts; the other bulb seated does not, nor the named one on the rim
    (its axis 2 cm off), nor held 1 cm above the floor."""
    assert seat(env, panda, "bulb0")
    assert not seat(env, panda, "bulb1")
    assert not seat(env, panda, "bulb0", offset=(RING_INNER + RING_WALL / 2, 0.0), lift=0.03)
    assert not seat(env, panda, "bulb0", lift=0.01)


def test_not_successful_while_the_bulb_is_held(env, panda) -> None:
    """NothingGrasped: the script's last turn without the release leaves the bulb seated, held: no
    success; opened there, it counts."""
    seed = panda.first_seed_turned_into(env, 1, 4)

    def held(waypoints):
        return [*waypoints[:5], dataclasses.replace(waypoints[5], gripper_open=False)]

    panda.run_waypoints(env, seed, 4, held)
    definition, physics = env.task.definition, env.physics
    assert definition.seated(physics, definition.bulb)
    assert physics.model.ptr.body(definition.bulb).id in physics.grasped_bodies()
    assert not definition.success(physics)
    controller = MotionController(env)
    controller.reset()
    waypoints = definition.waypoints(physics)
    controller.execute(waypoints[5])
    controller.execute(waypoints[6])
    assert definition.success(physics)
