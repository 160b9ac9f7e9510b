"""push_buttons: determinism, RLBench's variation mapping, ordered success, keyframe heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from aloha_gpa.data.keyframes import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.motion import MotionController
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.envs.panda.tasks.push_buttons import (
    BUTTON_COLORS,
    PRESS_THRESHOLD,
    PRESSED_RGB,
    UNPRESSED_RGB,
    variation_colours,
)

TASK = "push_buttons"


@pytest.fixture(scope="module")
def env():
    return load(TASK, cameras=())


def _scene(env) -> np.ndarray:
    model = env.physics.model.ptr
    return np.concatenate([env.physics.data.qpos.copy(), model.body_pos.ravel(), model.geom_rgba.ravel()])


def _reset(env, seed: int, variation: int) -> None:
    env.task.random.seed(seed)
    env.task.config = env.task.config.replace(variation=variation)
    env.reset()


def _record(env, seed: int, variation: int):
    velocities, gripper = [], []

    def keep(time_step) -> None:
        velocities.append(time_step.observation["joint_velocities"])
        gripper.append(time_step.observation["gripper_open"][0])

    result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
    return result, np.array(velocities), np.array(gripper)


def _set_press(env, button: int, depth: float) -> None:
    physics = env.physics
    physics.data.qpos[physics.model.ptr.joint(f"button{button}_joint").qposadr[0]] = depth
    physics.forward()


def test_same_seed_same_scene_and_demo(env) -> None:
    """A seed fixes the buttons' places and colours and the whole demo; another seed moves them."""
    first, *_ = _record(env, 3, 2)
    _reset(env, 3, 2)
    scene_a = _scene(env)
    second, *_ = _record(env, 3, 2)
    _reset(env, 3, 2)
    assert np.array_equal(scene_a, _scene(env))
    assert first.keyframe_steps == second.keyframe_steps
    assert np.array_equal(first.keyframe_actions, second.keyframe_actions)
    _reset(env, 4, 2)
    assert not np.array_equal(scene_a, _scene(env))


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


def test_every_variation_builds_and_is_described(env) -> None:
    """All 50 build: the named colours on buttons 0.., distinct distractors, descriptions naming them."""
    rgb = dict(BUTTON_COLORS)
    texts: dict[tuple[str, ...], str] = {}
    for variation in range(50):
        _reset(env, variation, variation)
        definition, model = env.task.definition, env.physics.model.ptr
        colours = variation_colours(variation)
        assert definition.button_colours[: len(colours)] == colours
        assert len(set(definition.button_colours)) == 3
        for i, name in enumerate(definition.button_colours):
            assert np.allclose(model.geom(f"button{i}_base").rgba[:3], rgb[name])
            assert np.allclose(model.geom(f"button{i}_cap").rgba[:3], UNPRESSED_RGB)
        descriptions = definition.descriptions(variation)
        assert len(descriptions) == 3 and env.task.description == descriptions[0]
        assert all(all(colour in text for colour in colours) for text in descriptions)
        assert texts.setdefault(colours, descriptions[0]) == descriptions[0]
    assert len(set(texts.values())) == len(texts)  # distinct orders, distinct instructions


@pytest.mark.parametrize(("seed", "variation"), [(0, 2), (1, 1)])
def test_success_only_at_the_scripted_end(env, seed: int, variation: int) -> None:
    """False at reset, true after the presses (and still once the caps spring back), caps lit."""
    _reset(env, seed, variation)
    definition, physics = env.task.definition, env.physics
    assert not definition.success(physics)
    result, velocities, gripper = _record(env, seed, variation)
    assert result.success and definition.success(physics) and env.task.progress.success
    assert discover_keyframes(velocities, gripper) == result.keyframe_steps
    count = len(variation_colours(variation))
    assert len(result.keyframe_steps) == 3 * count
    assert result.keyframe_actions[:, 8].tolist() == [0.0, 1.0, 1.0] * count
    assert not any(definition.pressed(physics))  # the springs pushed the caps back up
    for i in range(3):
        lit = np.allclose(physics.model.ptr.geom(f"button{i}_cap").rgba[:3], PRESSED_RGB)
        assert lit == (i < count)


def test_pressing_in_the_wrong_order_fails(env) -> None:
    """The script's presses of a 2-button variation run in reverse order: no success."""
    env.task.random.seed(6)
    env.task.config = env.task.config.replace(variation=1)
    controller = MotionController(env)
    controller.reset(env.reset())
    waypoints = env.task.definition.waypoints(env.physics)
    for waypoint in waypoints[3:] + waypoints[:3]:  # the second button first
        controller.execute(waypoint)
    assert all(env.task.definition.lit[:2])  # both were pressed
    assert not env.task.definition.success(env.physics)
    assert not env.task.progress.success


def test_success_pointer_follows_rlbench(env) -> None:
    """Presses count only in turn; a distractor is ignored; a press out of turn must be repeated."""
    _reset(env, 0, 2)  # maroon, green, blue on buttons 0, 1, 2
    definition, physics = env.task.definition, env.physics
    for button, expected in [(1, False), (0, False), (1, False)]:  # button 1 out of turn, then 0, then 1
        _set_press(env, button, 2 * PRESS_THRESHOLD)
        assert definition.success(physics) is expected
        _set_press(env, button, 0.0)
    assert definition.next_button == 2
    _set_press(env, 2, 0.5 * PRESS_THRESHOLD)  # under the threshold: not pressed
    assert not definition.success(physics)
    _set_press(env, 2, 2 * PRESS_THRESHOLD)
    assert definition.success(physics)
    _set_press(env, 2, 0.0)
    assert definition.success(physics)
    _reset(env, 0, 1)  # maroon, green; button 2 a distractor
    for button in (2, 0, 1):
        _set_press(env, button, 2 * PRESS_THRESHOLD)
        env.task.definition.success(physics)
        _set_press(env, button, 0.0)
    assert env.task.definition.success(physics)
