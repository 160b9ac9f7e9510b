"""Shared set-up of the Panda task tests (``test_task_*.py``).

A test module names its task in ``TASK``; the ``env`` fixture loads it once per module (no
cameras). The ``panda`` fixture hands out the helpers below as one namespace (this folder is not a
package, so its tests cannot import them by name): ``panda.reset``, ``panda.scene``,
``panda.record``, ``panda.set_joint``, ``panda.run_waypoints``, ``panda.assert_described``,
``panda.assert_deterministic``, ``panda.assert_heuristic_matches`` and
``panda.first_seed_turned_into``.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from aloha_gpa.data.keyframe.heuristic import discover_keyframes
from aloha_gpa.envs import load
from aloha_gpa.envs.panda.motion import MotionController
from aloha_gpa.envs.panda.scripted import ScriptResult, run_script


def reset(env, seed: int, variation: int | None):
    """Reset ``env`` with ``seed`` and ``variation`` (``None``: drawn from the seed); returns the
    task definition and the physics."""
    env.task.begin_episode(seed, variation)
    env.reset()
    return env.task.definition, env.physics


def scene(env) -> np.ndarray:
    """The scene as one array: joint positions, bodies' model and world positions, geom colours."""
    physics = env.physics
    model, data = physics.model.ptr, physics.data
    return np.concatenate([data.qpos, model.body_pos.ravel(), data.xpos.ravel(), model.geom_rgba.ravel()])


def record(env, seed: int, variation: int | None) -> tuple[ScriptResult, dict[str, np.ndarray]]:
    """Run the task's script; returns its result and every observation stacked over the frames
    (key -> (frames, ...) array, the reset's frame first)."""
    frames: list[dict[str, np.ndarray]] = []

    def keep(time_step) -> None:
        frames.append(time_step.observation)

    result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
    return result, {key: np.array([frame[key] for frame in frames]) for key in frames[0]}


def set_joint(env, joint: str, value: float) -> None:
    """Set the (hinge or slide) ``joint``'s position to ``value`` and update the kinematics."""
    physics = env.physics
    physics.data.qpos[physics.model.ptr.joint(joint).qposadr[0]] = value
    physics.forward()


def assert_described(env, variation: int, *words: str) -> tuple[str, ...]:
    """The task's descriptions of ``variation`` (at least 3) all contain every one of ``words``, and
    the environment's description (after a reset with it) is the first; returns them."""
    descriptions = env.task.definition.descriptions(variation)
    assert len(descriptions) >= 3 and all(word in text for text in descriptions for word in words)
    assert env.task.description == descriptions[0]
    return descriptions


def run_waypoints(env, seed: int, variation: int, select) -> None:
    """Reset with ``seed`` and ``variation`` and move the arm through ``select(waypoints)`` of the
    task's script with the motion controller (a part of the script, or its waypoints reordered)."""
    env.task.begin_episode(seed, variation)
    controller = MotionController(env)
    env.reset()
    controller.reset()
    for waypoint in select(env.task.definition.waypoints(env.physics)):
        controller.execute(waypoint)


def assert_deterministic(
    env, seed: int, variation: int | None = None, demo_variation: int | None = None
) -> int:
    """A seed fixes the variation (when ``variation`` is ``None``), the scene, at every reset with
    it (after a reset or a scripted run), and the whole scripted demo (run with ``demo_variation``,
    default the seed's variation); the next seed gives another scene. Returns the variation."""
    reset(env, seed, variation)
    first, drawn = scene(env), env.task.variation
    demo = drawn if demo_variation is None else demo_variation
    runs = []
    for _ in range(2):
        reset(env, seed, variation)
        assert np.array_equal(first, scene(env)) and env.task.variation == drawn
        runs.append(run_script(env, seed, variation=demo))
    reset(env, seed, variation)
    assert np.array_equal(first, scene(env)) and env.task.variation == drawn
    assert runs[0].keyframe_steps == runs[1].keyframe_steps
    assert np.array_equal(runs[0].keyframe_actions, runs[1].keyframe_actions)
    reset(env, seed + 1, drawn)
    assert not np.array_equal(first, scene(env))
    return drawn


def assert_heuristic_matches(env, seed: int, variation: int) -> tuple[ScriptResult, dict[str, np.ndarray]]:
    """The script succeeds (its result and the task's test now) and PerAct's keyframe heuristic
    finds its keyframes in the recorded frames; returns :func:`record`'s result and frames."""
    result, frames = record(env, seed, variation)
    assert result.success and env.task.definition.success(env.physics)
    found = discover_keyframes(frames["joint_velocities"], frames["gripper_open"][:, 0])
    assert found == result.keyframe_steps
    return result, frames


def first_seed_turned_into(env, quadrant: int, variation: int) -> int:
    """The first seed whose layout turn (the definition's ``yaw``) lies in ``quadrant`` (0: [-180,
    -90) deg, ..., 3: [90, 180)) with ``variation``."""

    def turned(seed: int) -> bool:
        definition, _ = reset(env, seed, variation)
        return int((definition.yaw + np.pi) // (np.pi / 2)) == quadrant

    return next(seed for seed in itertools.count() if turned(seed))


HELPERS = SimpleNamespace(
    reset=reset,
    scene=scene,
    record=record,
    set_joint=set_joint,
    run_waypoints=run_waypoints,
    assert_described=assert_described,
    assert_deterministic=assert_deterministic,
    assert_heuristic_matches=assert_heuristic_matches,
    first_seed_turned_into=first_seed_turned_into,
)


@pytest.fixture(scope="module")
def env(request):
    """The continuous environment of the test module's ``TASK``, without cameras."""
    return load(request.module.TASK, cameras=())


@pytest.fixture(scope="session")
def panda() -> SimpleNamespace:
    """This file's helpers, as one namespace."""
    return HELPERS
