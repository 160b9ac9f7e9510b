"""GPA for keyframe policies: grasp targets, the detector, the frozen stage, PLoFusion's alignment, c_ram."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import default_collate

from aloha_gpa.data.keyframe.dataset import KeyframeDataset, grasp_keyframes, grasp_pairs, keyframe_files
from aloha_gpa.data.keyframe.episode import KeyframeEpisode
from aloha_gpa.geometry import SCENE_BOUNDS
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector, detector_config, grasp_errors
from aloha_gpa.models.keyframe.policy import KeyframePolicy
from models.keyframe.conftest import TINY  # tests/ is on sys.path (rootdir conftest)

torch.set_num_threads(1)


def made_episode(opened: list[float], steps: list[int], start_open: float = 1.0) -> KeyframeEpisode:
    actions = np.zeros((len(steps), 9))
    actions[:, 3] = 1.0
    actions[:, 7] = opened
    length = steps[-1] + 1
    return KeyframeEpisode(
        path=Path("made.hdf5"), task="made", variation=0, seed=0, success=True, descriptions=("d",), env={},
        keyframe_steps=np.array(steps), keyframe_actions=actions,
        low_dim={"gripper_open": np.full(length, start_open)}, image_steps=np.arange(length), cameras=(),
    )  # fmt: skip


def test_grasp_targets_are_the_gripper_closing_keyframes():
    episode = made_episode(opened=[1, 0, 0, 1, 0, 1], steps=[10, 20, 30, 40, 50, 60])
    assert grasp_keyframes(episode) == [1, 4]  # open -> closed at keyframes 1 and 4
    assert grasp_keyframes(made_episode([0, 1], [5, 10], start_open=1.0)) == [0]  # closes at the first
    assert grasp_keyframes(made_episode([0, 1], [5, 10], start_open=0.0)) == []  # already closed
    pairs = dict(grasp_pairs(episode, every=10))
    assert pairs[0] == 1 and pairs[10] == 1  # frames before the first grasp -> keyframe 1
    assert pairs[20] == 4 and pairs[40] == 4  # after it, the next grasp
    assert pairs[50] == -1 and pairs[60] == -1  # none pending after the last


@pytest.fixture(scope="module")
def grasp_set(keyframe_tasks) -> KeyframeDataset:
    files = keyframe_files([keyframe_tasks])
    return KeyframeDataset(files, cameras=TINY["cameras"], max_points=2048, pairs=grasp_pairs)


def test_grasp_dataset_labels(grasp_set):
    for index in range(len(grasp_set)):
        _, item = grasp_set.locate(index)
        sample = grasp_set[index]
        episode = grasp_set.episodes[item.episode]
        assert bool(sample["pending"]) == (item.keyframe >= 0)
        if item.keyframe >= 0:
            assert item.keyframe in grasp_keyframes(episode)
            assert np.allclose(sample["position"], episode.keyframe_actions[item.keyframe, :3], atol=1e-6)
        else:
            assert np.allclose(sample["position"], episode.tcp_pose[item.step, :3], atol=1e-6)


def test_detector_trains_and_predicts(grasp_set):
    torch.manual_seed(0)
    detector = KeyframeGraspDetector(KeyframeConfig(network="rvt2", **TINY))
    batch = default_collate([grasp_set[i] for i in range(4)])
    loss, terms = detector(batch)
    loss.backward()
    assert set(terms) == {"loss", "heatmaps", "rotation", "pending"}
    assert all(p.grad is not None for p in detector.parameters())
    errors = grasp_errors(detector.eval().predict(batch), batch)
    assert errors["position_error_m"].shape == (4,) and errors["pending_correct"].dtype == bool


def gpa_policy(network: str, **config) -> KeyframePolicy:
    policy_config = KeyframeConfig(network=network.removeprefix("gpa_"), **{**TINY, **config})
    detector = KeyframeGraspDetector(detector_config(policy_config))
    return KeyframePolicy(network, policy_config, grasp=detector.frozen_stage())


@pytest.mark.parametrize("network", ["gpa_rvt2", "gpa_c2f_ram"])
def test_gpa_trunk_stays_frozen_while_the_policy_trains(network, keyframe_tasks):
    torch.manual_seed(0)
    policy = gpa_policy(network)
    dataset = KeyframeDataset(keyframe_files([keyframe_tasks]), cameras=TINY["cameras"], max_points=2048)
    batch = default_collate([dataset[i] for i in range(4)])
    frozen = {k: v.clone() for k, v in policy.network.grasp.state_dict().items()}
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-2)
    policy.train()
    assert not policy.network.grasp.training  # dropout off inside the frozen stage
    for _ in range(2):
        loss, _ = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert all(torch.equal(frozen[k], v) for k, v in policy.network.grasp.state_dict().items())
    assert all(p.grad is None for p in policy.network.grasp.parameters())
    trainable = [n for n, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    assert trainable == []


def test_plofusion_meets_each_pixel_with_the_grasp_feature_of_the_same_pixel(keyframe_tasks):
    """No attention layer and a projection that keeps only the grasp half: the fused map the heads
    and the heatmap read is then exactly the grasp stage's map, so every location met its own
    grasp feature."""
    torch.manual_seed(0)
    policy = gpa_policy("gpa_rvt2", fusion_layers=0).eval()
    channels = 2 * TINY["im_channels"]
    with torch.no_grad():
        policy.network.fusion.project.weight.copy_(
            torch.cat([torch.zeros(channels, channels), torch.eye(channels)], 1)
        )
        policy.network.fusion.project.bias.zero_()
    views, proprio, descriptions = torch.randn(2, 3, 10, 16, 16), torch.zeros(2, 4), ["a", "b"]
    output = policy.fine_output(views, proprio, policy.network.language(descriptions), descriptions)
    grasp = policy.network.grasp(views, proprio, descriptions)
    assert torch.allclose(output.features, grasp, atol=1e-5)
    assert torch.allclose(output.heatmaps, policy.network.fine.upsample(grasp), atol=1e-5)


@pytest.mark.parametrize("network", ["gpa_rvt2", "gpa_c2f_ram"])
def test_grasp_features_move_the_fine_translation_heatmap(network):
    """The paper's Q_F = Upsample[MLP_trans(F_GPA)]: other detector features give another fine
    heatmap of the same zoomed views, while the coarse stage does not see the detector."""
    torch.manual_seed(0)
    policy = gpa_policy(network).eval()
    generator = torch.Generator().manual_seed(1)
    low, high = torch.tensor(SCENE_BOUNDS[:3]), torch.tensor(SCENE_BOUNDS[3:])
    batch = {
        "points": low + (high - low) * torch.rand(2, 512, 3, generator=generator),
        "colors": torch.rand(2, 512, 3, generator=generator),
        "mask": torch.ones(2, 512, dtype=torch.bool),
        "proprio": torch.zeros(2, 4),
        "description": ["a", "b"],
    }
    before = policy.predict(batch)
    with torch.no_grad():
        for parameter in policy.network.grasp.stage.fc_out.parameters():
            parameter.add_(torch.randn_like(parameter))
    after = policy.predict(batch)
    assert torch.equal(before.coarse_heatmaps, after.coarse_heatmaps)
    assert torch.equal(before.fine_views, after.fine_views)  # same zoom, same fine input
    assert not torch.allclose(before.fine_heatmaps, after.fine_heatmaps, atol=1e-3)


def test_non_gpa_fine_stage_is_the_plain_stage():
    torch.manual_seed(0)
    policy = KeyframePolicy("rvt2", KeyframeConfig(network="rvt2", **TINY)).eval()
    views, proprio, descriptions = torch.randn(2, 3, 10, 16, 16), torch.zeros(2, 4), ["a", "b"]
    language = policy.network.language(descriptions)
    fused = policy.fine_output(views, proprio, language, descriptions)
    plain = policy.network.fine(views, proprio, language)
    assert torch.equal(fused.heatmaps, plain.heatmaps) and torch.equal(fused.features, plain.features)


def test_c_ram_has_no_fine_stage(keyframe_tasks):
    config = KeyframeConfig(network="c2f_ram", coarse_only=True, **TINY)
    policy = KeyframePolicy("c_ram", config)
    assert policy.network.fine is None
    dataset = KeyframeDataset(keyframe_files([keyframe_tasks]), cameras=TINY["cameras"], max_points=2048)
    batch = default_collate([dataset[i] for i in range(2)])
    loss, terms = policy.train()(batch)
    loss.backward()
    assert terms["fine_heatmap"] == 0.0
    prediction = policy.eval().predict(batch)
    assert torch.equal(prediction.fine_heatmaps, prediction.coarse_heatmaps)
    assert prediction.actions().shape == (2, 9)
    with pytest.raises(ValueError, match="policy 'c_ram': its config names"):
        KeyframePolicy("c_ram", KeyframeConfig(network="c2f_ram", **TINY))
    with pytest.raises(ValueError, match="needs a grasp detector"):
        KeyframePolicy("gpa_rvt2", KeyframeConfig(network="rvt2", **TINY))
