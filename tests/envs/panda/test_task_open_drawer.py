"""open_drawer: determinism, variations, success test, reach-aware sampling, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.constants import SCENE_BOUNDS
from aloha_gpa.envs.panda.tasks.open_drawer import DRAWERS, MIN_TURN, YAW_RANGE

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


def test_cabinet_inside_the_cube_and_turned_off_the_blind_band(env, panda) -> None:
    """Every cabinet geom lies inside the workspace cube; the yaw keeps clear of the band the arm
    cannot reach with a horizontal hand (around half the handles' bearing)."""
    model, data = env.physics.model.ptr, env.physics.data.ptr
    geoms = [g for g in range(model.ngeom) if model.geom(g).name.startswith(("cabinet_", "drawer_"))]
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    for seed in range(8):
        panda.reset(env, seed, seed % 3)
        definition = env.task.definition
        assert abs(definition.yaw) <= YAW_RANGE
        assert abs(definition.yaw - definition.bearing / 2) >= MIN_TURN - 1e-9
        for geom in geoms:
            extent = np.abs(data.geom_xmat[geom].reshape(3, 3)) @ model.geom_size[geom]
            assert np.all(data.geom_xpos[geom] - extent >= low) and np.all(
                data.geom_xpos[geom] + extent <= high
            )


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
