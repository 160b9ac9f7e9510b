"""Episodes for the data tests: tiny synthetic ones, and a few small real recordings."""

import dataclasses

import numpy as np
import pytest

from aloha_gpa.data import Episode, EpisodeInfo, folders, write_episode
from aloha_gpa.data.chunk.generate import GenerateConfig, generate
from aloha_gpa.envs import EnvConfig, RenderConfig

SMALL = (24, 32)


def assert_same_episode(x: Episode, y: Episode) -> None:
    """Two read-back episodes hold the same per-step arrays, frames and outcome."""
    for key in ("qpos", "qvel", "action", "reward"):
        np.testing.assert_array_equal(getattr(x, key), getattr(y, key))
    assert list(x.images) == list(y.images)
    for camera in x.images:
        np.testing.assert_array_equal(x.images[camera], y.images[camera])
    outcome = ("task", "seed", "success", "max_stage")
    assert [getattr(x.info, k) for k in outcome] == [getattr(y.info, k) for k in outcome]


def synthetic_episode(length: int = 12, cameras=("top", "angle"), size=SMALL, seed: int = 0) -> Episode:
    """A random but well-formed episode (values are arbitrary; shapes and dtypes are the point)."""
    rng = np.random.default_rng(seed)
    action = rng.uniform(-1, 1, (length, 14)).astype(np.float32)
    action[:, [6, 13]] = np.linspace(1, 0, length)[:, None]  # both grippers close once
    return Episode(
        qpos=rng.normal(size=(length, 14)).astype(np.float32),
        qvel=rng.normal(size=(length, 14)).astype(np.float32),
        action=action,
        images={c: rng.integers(0, 256, (length, *size, 3), dtype=np.uint8) for c in cameras},
        reward=rng.integers(0, 5, length).astype(np.uint8),
        info=EpisodeInfo(
            task="transfer_cube",
            control_hz=50,
            seed=seed,
            physics="act2023",
            initial_env_state=rng.normal(size=7),
            success=True,
            strict_success=False,
            max_stage=4,
            grasp_steps={"left": np.array([3, 9]), "right": np.array([], dtype=np.int64)},
        ),
    )


@pytest.fixture
def episode_file(tmp_path):
    path = tmp_path / folders.episode_filename(0)
    write_episode(path, synthetic_episode())
    return path


def small_config(out, **overrides) -> GenerateConfig:
    """A quick recording: small fast-rendered frames of two cameras.

    ``overrides`` may name fields of the ``EnvConfig`` (``physics``, ``cameras``, ...) as well as
    of the ``GenerateConfig`` (``episodes``, ``workers``, ...).
    """
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    env_settings = {
        "task": "transfer_cube",
        "cameras": ("top", "left_wrist"),
        "image_size": SMALL,
        "render": RenderConfig.fast(),
    }
    env_settings.update({k: v for k, v in overrides.items() if k in env_fields})
    settings = {"out": out, "episodes": 2}
    settings.update({k: v for k, v in overrides.items() if k not in env_fields})
    return GenerateConfig(env=EnvConfig(**env_settings), **settings)


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """Two real scripted transfer-cube demos (50 Hz) and their manifest."""
    out = tmp_path_factory.mktemp("recorded")
    manifest = generate(small_config(out), show_progress=False)
    return out, manifest
