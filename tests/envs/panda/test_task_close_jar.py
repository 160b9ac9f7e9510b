"""close_jar: determinism, variations, the success region, and the keyframe heuristic on its demos."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aloha_gpa.envs.panda.objects import place_free_body
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.task import COLORS
from aloha_gpa.envs.panda.tasks.close_jar import (
    JAR_TOP,
    JARS,
    LID_HALF_HEIGHT,
    SUCCESS_HEIGHT,
    SUCCESS_RADIUS,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "close_jar"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the variation, the scene and the whole demo; another seed gives another scene."""
    panda.assert_deterministic(env, 5)


def test_every_variation_colours_the_target_jar_and_names_it(env, panda) -> None:
    """20 variations: the target jar (jar v % 2) in colour v, the other jar another colour."""
    firsts = set()
    for variation, (colour, rgb) in enumerate(COLORS):
        definition, physics = panda.reset(env, variation, variation)
        assert definition.target == JARS[variation % 2]
        other = JARS[1 - variation % 2]
        np.testing.assert_allclose(physics.model.ptr.geom(f"{definition.target}_body").rgba[:3], rgb)
        assert not np.allclose(physics.model.ptr.geom(f"{other}_body").rgba[:3], rgb)
        firsts.add(panda.assert_described(env, variation, f"{colour} jar")[0])
    assert len(firsts) == len(COLORS)


def test_objects_are_apart_and_inside_the_workspace(env, panda) -> None:
    """Jars and lid never overlap (15 / 19 cm between centres) and stay inside RVT's cube."""
    for seed in range(20):
        _, physics = panda.reset(env, seed, 0)
        points = [physics.body_position(name) for name in (*JARS, "lid")]
        assert np.linalg.norm(points[0][:2] - points[1][:2]) >= 0.15
        assert min(np.linalg.norm(points[2][:2] - jar[:2]) for jar in points[:2]) >= 0.19
        for point in points:
            assert np.all(point >= SCENE_BOUNDS[:3]) and np.all(point <= SCENE_BOUNDS[3:])


@pytest.mark.parametrize(("seed", "variation"), [(0, 4), (1, 13)])
def test_success_only_with_the_lid_on_the_target_jar(env, panda, seed: int, variation: int) -> None:
    """False at reset; true after the script, whose keyframes PerAct's heuristic finds; settled: false
    with the lid on the other jar (the wrong jar), true on the target jar; false lifted 6 cm above it."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    assert len(result.keyframe_steps) == 8
    other = physics.body_position(JARS[1 - JARS.index(definition.target)])
    _put_lid(physics, other, settle=True)
    assert not definition.success(physics)
    target = physics.body_position(definition.target)
    _put_lid(physics, target, settle=True)
    assert definition.success(physics)
    place_free_body(physics, "lid", np.array([*target[:2], JAR_TOP + 0.06]))
    physics.forward()
    assert not definition.success(physics)


def _put_lid(physics, jar: np.ndarray, settle: bool) -> None:
    """The lid 2 mm above the neck of the jar at ``jar``; ``settle``: then 0.6 s of physics."""
    place_free_body(physics, "lid", np.array([*jar[:2], JAR_TOP + LID_HALF_HEIGHT + 0.002]))
    physics.forward()
    for _ in range(300 if settle else 0):
        physics.step()


def test_a_lid_held_above_the_jar_does_not_count(env, monkeypatch) -> None:
    """NothingGrasped (stepjam master, PerAct fork): the script without its release, the lid held 3 cm
    above the target jar inside the success region, is no success."""
    definition = env.task.definition
    script = definition.waypoints

    def holding(physics):
        waypoints = script(physics)[:5]
        place = waypoints[4]
        held = dataclasses.replace(place, position=place.position + [0.0, 0.0, 0.03], gripper_open=False)
        return [*waypoints[:4], held]

    monkeypatch.setattr(definition, "waypoints", holding)
    result = run_script(env, 3, variation=6)
    physics = env.physics
    offset = physics.body_position("lid") - physics.body_position(definition.target)
    assert not result.failure and physics.grasped_bodies()
    assert np.linalg.norm(offset[:2]) < SUCCESS_RADIUS
    assert 0.0 < offset[2] - (JAR_TOP - physics.body_position(definition.target)[2]) < SUCCESS_HEIGHT
    assert not definition.success(physics)
