"""The policy sees the same first frame in evaluation as in training (nothing is trained).

A real recorded episode's frame t=0, as ``DemoDataset`` gives it at the policy's input size, is
compared with the evaluation pipeline's view of the same start state: the env renders at the
recorded size and ``policy_observation`` resizes with the same ``prepare_frames``.
"""

import pytest
import torch

from aloha_gpa.data import DemoDataset, episode_files, read_episode, read_recording
from aloha_gpa.data.chunk.generate import GenerateConfig, generate
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.evaluation import EvalConfig, make_vector_env
from aloha_gpa.evaluation.chunk.rollout import policy_observation

RECORDED = (60, 80)
POLICY_INPUT = (32, 40)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One real transfer-cube episode (top camera, 60x80, fast render): (recording, file, seed)."""
    out = tmp_path_factory.mktemp("recorded")
    env = EnvConfig("transfer_cube", cameras=("top",), image_size=RECORDED, render=RenderConfig.fast())
    generate(GenerateConfig(env=env, out=out, episodes=1), show_progress=False)
    (file,) = episode_files(out)
    return read_recording(out, minimum=1), file, read_episode(file, cameras=()).info.seed


def training_frame(file):
    """Frame t=0 as training sees it: (1, 3, 32, 40) uint8."""
    return DemoDataset([file], chunk_size=1, cameras=("top",), input_size=POLICY_INPUT)[0]["images"]


def evaluation_frame(config, seed):
    """The first observation's images as ``evaluate`` hands them to the policy: (1, 3, h, w)."""
    env = make_vector_env(config, 1)
    try:
        obs, _ = env.reset(seed=[seed])
        return policy_observation(obs, config, torch.device("cpu"))["images"][0]
    finally:
        env.close()


def test_evaluation_frames_equal_the_training_frames(recorded):
    """Exactly equal (measured max abs difference: 0): the same render at the recorded size,
    losslessly stored (lzf), then the same resize."""
    recording, file, seed = recorded
    assert recording.env.image_size == RECORDED and recording.env.render.is_fast
    config = EvalConfig(env=recording.env, input_size=POLICY_INPUT, episodes=1, seed=seed)
    expected = training_frame(file)
    assert expected.shape == (1, 3, *POLICY_INPUT) and expected.dtype == torch.uint8
    assert torch.equal(evaluation_frame(config, seed), expected)


def test_rendering_at_the_input_size_differs_from_the_training_frames(recorded):
    """Why evaluation renders at the recorded size: a 32x40 render is not a resized 60x80 one
    (measured: max abs difference 136, mean 8.3 grey levels)."""
    recording, file, seed = recorded
    config = EvalConfig(
        env=recording.env.replace(image_size=POLICY_INPUT), input_size=None, episodes=1, seed=seed
    )
    direct = evaluation_frame(config, seed)
    expected = training_frame(file)
    assert direct.shape == expected.shape and not torch.equal(direct, expected)
    assert (direct.float() - expected.float()).abs().mean() > 1  # not rounding: other pixels
