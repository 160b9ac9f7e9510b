"""A tiny data folder for the training tests: three synthetic 60x80 one-camera episodes."""

import json

import pytest
import torch

from aloha_gpa.data import folders, write_episode
from aloha_gpa.envs import EnvConfig, RenderConfig
from data.conftest import synthetic_episode  # tests/ is on sys.path (rootdir conftest)

torch.set_num_threads(1)

SIZE = (60, 80)  # the smoke preset's image size, so frames are used as recorded
ENV = EnvConfig("transfer_cube", cameras=("top",), image_size=SIZE, render=RenderConfig.fast())
"""The environment the synthetic episodes claim to be recorded in (manifest's ``env``)."""


def write_episodes(folder, filename=folders.episode_filename):
    """The three synthetic episodes, named ``filename(index)``."""
    for index in range(3):
        write_episode(
            folder / filename(index), synthetic_episode(24, cameras=("top",), size=SIZE, seed=index)
        )


@pytest.fixture(scope="session")
def data_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("episodes")
    write_episodes(folder)
    manifest = {"env": ENV.to_dict()}  # as `aloha-gpa generate` writes it (the field training reads)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


@pytest.fixture(scope="session")
def detector_folder(data_folder, tmp_path_factory):
    """A (barely) pretrained grasp detector for the gpa_* policies."""
    from aloha_gpa.training import make_grasp_config, pretrain_grasp

    out = tmp_path_factory.mktemp("grasp")
    pretrain_grasp(make_grasp_config(data_folder, out, preset="smoke", steps=2), show_progress=False)
    return out
