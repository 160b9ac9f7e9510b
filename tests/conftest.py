"""Shared test set-up: one torch thread (two-core machines), headless GL via the package."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest

import aloha_gpa  # noqa: F401  (selects EGL before anything imports mujoco)

KEYFRAME_TASKS = ("meat_off_grill", "push_buttons")
"""The two Panda tasks of the shared keyframe recording (short scripts, two variations each)."""


@pytest.fixture(scope="session")
def keyframe_tasks(tmp_path_factory):
    """A parent folder with two task folders of two small episodes each (front and wrist, 64 px)."""
    from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes
    from aloha_gpa.envs import EnvConfig, RenderConfig

    parent = tmp_path_factory.mktemp("keyframe_tasks")
    for task in KEYFRAME_TASKS:
        env = EnvConfig(task, render=RenderConfig.fast(), cameras=("front", "wrist"), image_size=(64, 64))
        generate_keyframes(
            KeyframeGenerateConfig(env=env, out=parent / task, episodes=2), show_progress=False
        )
    return parent
