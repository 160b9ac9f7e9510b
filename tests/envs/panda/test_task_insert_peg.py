"""insert_onto_square_peg: determinism, variations, the ring-on-the-peg test and the keyframe heuristic."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.insert_peg import (
    BASE_TOP,
    GRASP_HEIGHT,
    PEG_HALF,
    PEG_HEIGHT,
    PEG_TOP,
    PEGS,
    RING_DISTANCE,
    RING_HALF_HEIGHT,
    outside_base,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "insert_onto_square_peg"


SETTLE_STEPS = 300
"""Physics steps (0.6 s) for a ring set down by a test to come to rest."""


def _put_ring(definition, physics, xy: np.ndarray, height: float, settle: bool = False) -> None:
    """The ring at rest with its bottom ``height`` above the base's top, centred on ``xy``, turned
    square with the base; ``settle``: then let the physics run until it rests."""
    position = np.array([*xy, BASE_TOP + height + RING_HALF_HEIGHT])
    place_free_body(physics, "ring", position, definition.base_yaw)
    physics.forward()
    for _ in range(SETTLE_STEPS if settle else 0):
        physics.step()


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the variation, the target peg, the scene and the whole demo; another seed does not."""
    panda.assert_deterministic(env, 5)
    target = panda.reset(env, 5, None)[0].target
    assert panda.reset(env, 5, None)[0].target == target


def test_every_variation_colours_the_target_peg_and_names_it(env, panda) -> None:
    """20 variations: the target peg in colour v, the other two in two other, different colours."""
    firsts, targets = set(), set()
    for variation, (colour, rgb) in enumerate(COLORS):
        definition, physics = panda.reset(env, variation, variation)
        colours = {name: tuple(physics.model.ptr.geom(name).rgba[:3]) for name in PEGS}
        np.testing.assert_allclose(colours[definition.target], rgb)
        others = [colours[name] for name in PEGS if name != definition.target]
        assert len(set(others)) == 2 and not any(np.allclose(other, rgb) for other in others)
        firsts.add(panda.assert_described(env, variation, f"{colour} ")[0])
        targets.add(definition.target)
    assert len(firsts) == len(COLORS) and targets == set(PEGS)


def test_ring_is_clear_of_the_base_and_inside_the_workspace(env, panda) -> None:
    """The ring spawns 11 cm outside the base's footprint; every peg top and the ring are in RVT's cube."""
    for seed in range(20):
        definition, physics = panda.reset(env, seed, 0)
        ring = physics.body_position("ring")
        assert outside_base(ring[:2], definition.base_centre, definition.base_yaw) >= RING_DISTANCE
        for point in [ring] + [np.array([*definition.peg_position(name), PEG_TOP]) for name in PEGS]:
            assert np.all(point >= SCENE_BOUNDS[:3]) and np.all(point <= SCENE_BOUNDS[3:])


@pytest.mark.parametrize(("seed", "variation"), [(0, 3), (1, 17)])
def test_success_only_with_the_ring_around_the_target_peg(env, panda, seed: int, variation: int) -> None:
    """False at reset; true after the script, whose keyframes PerAct's heuristic finds; settled: true
    with the ring down the target peg, false down another; false with the ring centred on the target
    peg but in its upper half, at its top, or beside it."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    assert len(result.keyframe_steps) == 8
    peg = definition.peg_position(definition.target)
    other = definition.peg_position(next(name for name in PEGS if name != definition.target))
    _put_ring(definition, physics, other, 0.01, settle=True)
    assert not definition.success(physics)
    _put_ring(definition, physics, peg, 0.01, settle=True)
    assert physics.body_position("ring")[2] < BASE_TOP + RING_HALF_HEIGHT + 0.001  # it fell to the base
    assert definition.success(physics)
    _put_ring(definition, physics, peg, PEG_TOP - BASE_TOP)
    assert not definition.success(physics)
    _put_ring(
        definition, physics, peg, PEG_HEIGHT / 2 - RING_HALF_HEIGHT + 0.002
    )  # the centre just in the upper half
    assert not definition.success(physics)
    _put_ring(definition, physics, peg + [2 * PEG_HALF, 0.0], 0.0)
    assert not definition.success(physics)
    _put_ring(definition, physics, peg, 0.0)
    assert definition.success(physics)


@pytest.mark.parametrize("ring_centre_below_top", [0.005, PEG_HEIGHT - RING_HALF_HEIGHT - 0.004])
def test_a_held_ring_does_not_count(env, monkeypatch, ring_centre_below_top: float) -> None:
    """The script up to the insertion without its release, the ring held with its centre just under
    the peg's top or near the base: around the peg, but no success while held."""
    definition = env.task.definition
    script = definition.waypoints

    def holding(physics):
        waypoints = script(physics)[:5]
        insert = waypoints[4]
        tcp_z = PEG_TOP - ring_centre_below_top - RING_HALF_HEIGHT + GRASP_HEIGHT
        held = dataclasses.replace(
            insert, position=np.array([*insert.position[:2], tcp_z]), gripper_open=False
        )
        return [*waypoints[:4], held]

    monkeypatch.setattr(definition, "waypoints", holding)
    result = run_script(env, 2, variation=4)
    physics = env.physics
    ring = physics.body_position("ring")
    offset = ring[:2] - definition.peg_position(definition.target)
    assert not result.failure and physics.grasped_bodies()
    assert np.all(np.abs(offset) < PEG_HALF) and ring[2] < PEG_TOP
    assert not definition.success(physics)


def test_base_turns_the_whole_circle(env, panda) -> None:
    """The peg base is turned uniformly in +-180 deg (RLBench's default base rotation)."""
    yaws = np.array([panda.reset(env, seed, 0)[0].base_yaw for seed in range(40)])
    assert yaws.min() < -0.8 * np.pi and yaws.max() > 0.8 * np.pi
