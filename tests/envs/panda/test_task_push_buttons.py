"""push_buttons: determinism, RLBench's variation mapping, ordered success, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.envs.panda.motion import MotionController
from aloha_gpa.envs.panda.tasks.push_buttons import (
    BUTTON_COLORS,
    CAP_RGB,
    MAX_BUTTONS,
    PRESS_THRESHOLD,
    variation_colours,
)

TASK = "push_buttons"


def test_same_seed_same_scene_and_demo(env, panda) -> None:
    """A seed fixes the buttons' places and colours and the whole demo; another seed moves them."""
    panda.assert_deterministic(env, 3, 2)


def test_variations_follow_rlbench_mapping() -> None:
    """Variation v presses the first 1 + v % 3 colours of permutation v // 3 of RLBench's 18 colours."""
    names = [name for name, _ in BUTTON_COLORS]
    assert len(names) == 18 and "red" not in names and "lime" not in names
    assert variation_colours(0) == ("maroon",)
    assert variation_colours(1) == ("maroon", "green")
    assert variation_colours(2) == ("maroon", "green", "blue")
    assert variation_colours(5) == ("maroon", "green", "navy")
    assert variation_colours(47) == ("maroon", "green", "white")
    assert variation_colours(49) == ("maroon", "blue")
    counts = [len(variation_colours(v)) for v in range(50)]
    assert counts == [1 + v % 3 for v in range(50)]


def test_every_variation_builds_and_is_described(env, panda) -> None:
    """All 50 build: the named colours on buttons 0.., distinct distractors, descriptions naming them."""
    rgb = dict(BUTTON_COLORS)
    texts: dict[tuple[str, ...], str] = {}
    for variation in range(50):
        definition, physics = panda.reset(env, variation, variation)
        model = physics.model.ptr
        colours = variation_colours(variation)
        assert definition.button_colours[: len(colours)] == colours
        assert len(set(definition.button_colours)) == 3
        for i, name in enumerate(definition.button_colours):
            assert np.allclose(model.geom(f"button{i}_base").rgba[:3], rgb[name])
            assert np.allclose(model.geom(f"button{i}_cap").rgba[:3], CAP_RGB)
        descriptions = panda.assert_described(env, variation, *colours)
        assert len(descriptions) == 3
        assert texts.setdefault(colours, descriptions[0]) == descriptions[0]
    assert len(set(texts.values())) == len(texts)  # distinct orders, distinct instructions


@pytest.mark.parametrize(("seed", "variation"), [(0, 2), (1, 1)])
def test_success_only_at_the_scripted_end(env, panda, seed: int, variation: int) -> None:
    """False at reset, true after the presses (two keyframes per button, RLBench's: above, press;
    the demo ends pressing the last cap, the earlier ones sprang back); the caps keep their colour
    (RLBench's recolouring never runs: its JointCondition never returns (True, True))."""
    definition, physics = panda.reset(env, seed, variation)
    assert not definition.success(physics)
    result, _ = panda.assert_heuristic_matches(env, seed, variation)
    assert env.task.progress.success
    count = len(variation_colours(variation))
    assert len(result.keyframe_steps) == 2 * count
    assert result.keyframe_actions[:, 8].tolist() == [0.0, 1.0] * count
    assert definition.pressed(physics) == [i == count - 1 for i in range(MAX_BUTTONS)]
    for i in range(MAX_BUTTONS):
        assert np.allclose(physics.model.ptr.geom(f"button{i}_cap").rgba[:3], CAP_RGB)


def test_pressing_in_the_wrong_order_fails(env, panda) -> None:
    """The script's presses of a 2-button variation run in reverse order: both are pressed, no success."""
    deepest = np.zeros(MAX_BUTTONS)

    def keep(time_step) -> None:
        presses = [env.physics.joint_value(f"button{i}_joint") for i in range(MAX_BUTTONS)]
        np.maximum(deepest, presses, out=deepest)

    panda.reset(env, 6, 1)
    controller = MotionController(env, on_step=keep)
    controller.reset()
    waypoints = env.task.definition.waypoints(env.physics)
    for waypoint in waypoints[2:] + waypoints[:2]:  # the second button first
        controller.execute(waypoint)
    assert np.all(deepest[:2] > PRESS_THRESHOLD)
    assert not env.task.definition.success(env.physics)
    assert not env.task.progress.success


def test_success_pointer_follows_rlbench(env, panda) -> None:
    """Presses count only in turn; a distractor is ignored; a press out of turn must be repeated."""

    def press(button: int, depth: float) -> None:
        panda.set_joint(env, f"button{button}_joint", depth)

    definition, physics = panda.reset(env, 0, 2)  # maroon, green, blue on buttons 0, 1, 2
    for button, expected in [(1, False), (0, False), (1, False)]:  # button 1 out of turn, then 0, then 1
        press(button, 2 * PRESS_THRESHOLD)
        assert definition.success(physics) is expected
        press(button, 0.0)
    assert definition.next_button == 2
    press(2, 0.5 * PRESS_THRESHOLD)  # under the threshold: not pressed
    assert not definition.success(physics)
    press(2, 2 * PRESS_THRESHOLD)
    assert definition.success(physics)
    press(2, 0.0)
    assert definition.success(physics)
    panda.reset(env, 0, 1)  # maroon, green; button 2 a distractor
    for button in (2, 0, 1):
        press(button, 2 * PRESS_THRESHOLD)
        env.task.definition.success(physics)
        press(button, 0.0)
    assert env.task.definition.success(physics)


def test_buttons_turn_the_whole_circle(env, panda) -> None:
    """Each button is turned uniformly in +-180 deg, as RLBench's base and spawn boundary turn it."""
    yaws = []
    for seed in range(40):
        _, physics = panda.reset(env, seed, 0)
        for i in range(MAX_BUTTONS):
            w, _, _, z = physics.model.ptr.body(f"button{i}").quat
            yaws.append(2.0 * np.arctan2(z, w))
    yaws = np.array(yaws)
    assert yaws.min() < -0.9 * np.pi and yaws.max() > 0.9 * np.pi
    assert 0.15 < np.mean(np.abs(yaws) > 0.75 * np.pi) < 0.35
