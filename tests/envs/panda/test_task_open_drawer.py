"""open_drawer: determinism, variations, placement, success test, the script at every yaw."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.tasks.open_drawer import (
    BEARING_RANGE,
    DRAWERS,
    REACH_RANGE,
    YAW_RANGE,
)
from aloha_gpa.geometry import SCENE_BOUNDS

TASK = "open_drawer"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the scene and the whole scripted demo; another seed moves the cabinet."""
    panda.assert_deterministic(env, 3, 1)


def test_every_variation_builds_and_is_described(env, panda) -> None:
    """The three variations name their drawer, start closed and differ in their handle's height."""
    heights = []
    for variation, drawer in enumerate(DRAWERS):
        panda.reset(env, 0, variation)
        assert env.task.variation == variation
        assert panda.assert_described(env, variation, drawer)[0] == f"open the {drawer} drawer"
        assert all(env.physics.joint_value(f"drawer_{name}_joint") == 0.0 for name in DRAWERS)
        heights.append(env.task.definition.waypoints(env.physics)[1].position[2])
    assert heights == sorted(heights) and min(np.diff(heights)) > 0.1


def test_cabinet_inside_the_cube_at_every_extreme(env, panda) -> None:
    """Every cabinet geom lies inside the workspace cube, at drawn placements and at the corners of
    the placement ranges (farthest reach, widest bearing, widest yaw)."""
    model, data = env.physics.model.ptr, env.physics.data.ptr
    geoms = [g for g in range(model.ngeom) if model.geom(g).name.startswith(("cabinet_", "drawer_"))]
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    corners = [
        (REACH_RANGE[1], b, y) for b in (-BEARING_RANGE, BEARING_RANGE) for y in (-YAW_RANGE, YAW_RANGE)
    ]
    for seed in range(8 + len(corners)):
        definition, physics = panda.reset(env, seed, seed % 3)
        if seed >= 8:
            definition.place(physics, *corners[seed - 8])
            physics.forward()
        for geom in geoms:
            extent = np.abs(data.geom_xmat[geom].reshape(3, 3)) @ model.geom_size[geom]
            assert np.all(data.geom_xpos[geom] - extent >= low) and np.all(
                data.geom_xpos[geom] + extent <= high
            )


def test_yaw_uniform_over_rlbench_range(env, panda) -> None:
    """The yaw covers RLBench's whole +-22.5 deg uniformly (none of it left out), independent of
    the bearing; reach and bearing stay in their ranges."""
    draws = []
    for seed in range(900):
        definition, _ = panda.reset(env, seed, seed % 3)
        draws.append((definition.yaw, definition.bearing, definition.reach))
    yaw, bearing, reach = np.array(draws).T
    assert np.isclose(YAW_RANGE, np.pi / 8)
    assert np.all(np.abs(yaw) <= YAW_RANGE) and np.all(np.abs(bearing) <= BEARING_RANGE)
    assert np.all((reach >= REACH_RANGE[0]) & (reach <= REACH_RANGE[1]))
    assert yaw.min() < -0.98 * YAW_RANGE and yaw.max() > 0.98 * YAW_RANGE
    counts, _ = np.histogram(yaw, bins=9, range=(-YAW_RANGE, YAW_RANGE))
    assert counts.min() > 0.6 * len(yaw) / 9  # every 5 deg bin gets a fair share
    assert 0.27 < np.mean(np.abs(yaw) < np.deg2rad(7.5)) < 0.4  # 1/3 within +-7.5 deg
    assert abs(np.corrcoef(yaw, bearing)[0, 1]) < 0.1


@pytest.mark.parametrize("variation", range(3))
@pytest.mark.parametrize("turn", ["-22.5", "0", "+22.5", "half bearing"])
def test_script_succeeds_at_extreme_and_central_yaws(
    env, panda, monkeypatch, variation: int, turn: str
) -> None:
    """The script opens every drawer (and PerAct's heuristic finds its keyframes) with the cabinet
    turned to either end of the range, square to the table, and at half the handles' bearing (the
    old blind band's centre: the hand points about straight away from the shoulder); the pitched
    hand leaves the other drawers shut (its back clears the handle above)."""
    definition = env.task.definition
    drawn = definition.initialize

    def initialize(physics, random, variation) -> None:
        drawn(physics, random, variation)
        yaw = definition.bearing / 2 if turn == "half bearing" else np.deg2rad(float(turn))
        definition.place(physics, definition.reach, definition.bearing, yaw)

    monkeypatch.setattr(definition, "initialize", initialize)
    seed = 5 + variation
    panda.assert_heuristic_matches(env, seed, variation)
    others = [name for name in DRAWERS if name != DRAWERS[variation]]
    assert all(env.physics.joint_value(f"drawer_{name}_joint") < 1e-3 for name in others)
    if turn != "half bearing":
        assert definition.yaw == pytest.approx(np.deg2rad(float(turn)))


@pytest.mark.parametrize("variation", range(3))
def test_success_needs_the_named_drawer_past_the_threshold(env, panda, variation: int) -> None:
    """A drawer pulled half way (0.08 m) does not count, 0.16 m does (both held there through a few
    physics steps); another drawer pulled open does not count."""
    definition, physics = panda.reset(env, 0, variation)
    drawer, other = DRAWERS[variation], DRAWERS[(variation + 1) % 3]
    for joint, value, expected in ((drawer, 0.08, False), (drawer, 0.16, True), (other, 0.2, False)):
        panda.reset(env, 0, variation)
        panda.set_joint(env, f"drawer_{joint}_joint", value)
        for _ in range(5):
            physics.step()
        assert physics.joint_value(f"drawer_{joint}_joint") == pytest.approx(value, abs=2e-3)
        assert definition.success(physics) is expected


@pytest.mark.parametrize(("seed", "variation"), [(0, 0), (1, 2)])
def test_success_only_at_the_scripted_end(env, panda, seed: int, variation: int) -> None:
    """False at reset; true after the script (its keyframes found by PerAct's heuristic); false once
    the drawer is pushed back under 0.15 m, or when another drawer is the one open."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    panda.assert_heuristic_matches(env, seed, variation)
    drawer = DRAWERS[variation]
    panda.set_joint(env, f"drawer_{drawer}_joint", 0.14)
    assert not definition.success(physics)
    panda.set_joint(env, f"drawer_{drawer}_joint", 0.0)
    panda.set_joint(env, f"drawer_{DRAWERS[(variation + 1) % 3]}_joint", 0.2)
    assert not definition.success(physics)
