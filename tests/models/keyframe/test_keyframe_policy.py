"""The keyframe policy end to end: shapes, gradients, augmentation in training only, and overfitting."""

import numpy as np
import pytest
import torch
from torch.utils.data import default_collate

from aloha_gpa.data.keyframe.dataset import KeyframeDataset, keyframe_files
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector, detector_config
from aloha_gpa.models.keyframe.policy import KeyframePolicy
from aloha_gpa.rotation_bins import quaternion_to_bins
from models.keyframe.conftest import TINY  # tests/ is on sys.path (rootdir conftest)

torch.set_num_threads(1)

EXACT = {"dropout": 0.0, "zoom_noise": 0.0, "rotation_noise_bins": 0, "augment_translation": 0.0}


@pytest.fixture(scope="module")
def dataset(keyframe_tasks) -> KeyframeDataset:
    return KeyframeDataset(keyframe_files([keyframe_tasks]), cameras=TINY["cameras"], max_points=2048)


def batch_of(dataset: KeyframeDataset, indices) -> dict:
    return default_collate([dataset[i] for i in indices])


def peaks_agree(heatmaps: torch.Tensor, labels: torch.Tensor) -> bool:
    """Whether each view's peak is the label's peak pixel or a neighbour of it: a label is a
    Gaussian at a sub-pixel point, so its nearest pixels are near-tied and either is its argmax."""
    width = heatmaps.shape[-1]
    predicted, true = heatmaps.flatten(2).argmax(-1), labels.flatten(2).argmax(-1)
    rows, cols = (predicted // width - true // width).abs(), (predicted % width - true % width).abs()
    return bool((torch.maximum(rows, cols) <= 1).all())


def distinct_inputs(dataset: KeyframeDataset, per_task: int) -> list[int]:
    """Indices of samples whose inputs differ (an input is paired with every later keyframe, so
    samples sharing one have different targets and cannot all be fitted), ``per_task`` per task."""
    chosen, seen = [], set()
    for index in range(len(dataset)):
        task, item = dataset.locate(index)
        key = (item.episode, item.step)
        if key not in seen and sum(dataset.locate(i)[0] == task for i in chosen) < per_task:
            chosen.append(index)
            seen.add(key)
    return chosen


@pytest.mark.parametrize("network", ["rvt2", "c2f_ram"])
def test_loss_reaches_every_trainable_parameter(network, dataset):
    torch.manual_seed(0)
    policy = KeyframePolicy(network, KeyframeConfig(network=network, **TINY)).train()
    loss, terms = policy(batch_of(dataset, [0, 1]))
    loss.backward()
    assert set(terms) == {"loss", "coarse_heatmap", "fine_heatmap", "rotation", "gripper", "collision"}
    heatmap = (terms["coarse_heatmap"] + terms["fine_heatmap"]) / 2  # RVT: one mean over both stages' views
    assert np.isclose(
        terms["loss"], heatmap + 3 * terms["rotation"] + terms["gripper"] + terms["collision"], rtol=1e-5
    )
    without = [name for name, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    assert without == []
    assert all(torch.isfinite(p.grad).all() for p in policy.parameters() if p.grad is not None)


def test_coarse_only_loss_is_the_coarse_mean(dataset):
    """c_ram has no fine stage: its heatmap term is the coarse stage's mean alone (RVT-1's)."""
    torch.manual_seed(0)
    policy = KeyframePolicy("c_ram", KeyframeConfig(network="c2f_ram", coarse_only=True, **TINY)).train()
    _, terms = policy(batch_of(dataset, [0, 1]))
    assert terms["fine_heatmap"] == 0.0
    expected = terms["coarse_heatmap"] + 3 * terms["rotation"] + terms["gripper"] + terms["collision"]
    assert np.isclose(terms["loss"], expected, rtol=1e-5)


def test_prediction_shapes_and_actions(dataset):
    policy = KeyframePolicy("rvt2", KeyframeConfig(network="rvt2", **TINY)).eval()
    prediction = policy.predict(batch_of(dataset, [0, 1, 2]))
    assert prediction.position.shape == (3, 3) and prediction.quaternion.shape == (3, 4)
    assert prediction.coarse_views.shape == (3, 3, 10, 16, 16)
    assert prediction.fine_heatmaps.shape == (3, 3, 16, 16)
    actions = prediction.actions()
    assert actions.shape == (3, 9)
    assert np.allclose(np.linalg.norm(actions[:, 3:7], axis=1), 1, atol=1e-5)
    assert set(np.unique(actions[:, 7:])) <= {0.0, 1.0}


def test_augmentation_only_in_training(dataset):
    batch = batch_of(dataset, [0, 1])
    policy = KeyframePolicy("rvt2", KeyframeConfig(network="rvt2", **TINY))
    policy.eval()
    first = policy(batch)[1]
    assert policy(batch)[1] == first  # eval: no augmentation, no noise, no dropout
    policy.train()
    torch.manual_seed(1)
    noisy = policy(batch)[1]
    torch.manual_seed(1)
    assert policy(batch)[1] == noisy  # training noise comes from the torch RNG (restored on resume)
    assert noisy != first


def test_bf16_loss_stays_close_to_fp32(dataset):
    batch = batch_of(dataset, [0, 1])
    torch.manual_seed(0)
    policy = KeyframePolicy("c2f_ram", KeyframeConfig(network="c2f_ram", **TINY)).eval()
    fp32 = policy(batch)[0].item()
    policy.bf16 = True
    assert policy(batch)[0].item() == pytest.approx(fp32, rel=0.03)


@pytest.mark.parametrize(
    "network", ["rvt2", "c2f_ram", "gpa_rvt2", pytest.param("gpa_c2f_ram", marks=pytest.mark.slow)]
)
def test_overfits_a_handful_of_keyframes_of_two_tasks(network, dataset):
    """Six samples with distinct inputs (three per task), trained without noise: the coarse
    heatmaps peak at the label's peak (or its near-tied neighbour); with the fine stage zoomed at
    the keyframe (as in training) its argmax is exactly the label's (the centre pixel), the
    rotation bins, gripper and collision flags are exact, and the decoded point is within a fine
    pixel. An odd resolution puts the zoom centre on a pixel centre. The GPA policies fuse an
    untrained, frozen detector stage (what is tested is that the fusion still lets them fit)."""
    batch = batch_of(dataset, distinct_inputs(dataset, per_task=3))
    assert len(set(batch["task"].tolist())) == 2
    torch.manual_seed(0)
    sizes = {**TINY, "resolution": 15, "patch_size": 5}
    config = KeyframeConfig(network=network.removeprefix("gpa_"), **sizes, **EXACT, augment_yaw_deg=0.0)
    grasp = (
        KeyframeGraspDetector(detector_config(config)).frozen_stage() if network.startswith("gpa_") else None
    )
    policy = KeyframePolicy(network, config, grasp=grasp)
    optimizer = torch.optim.Adam([p for p in policy.parameters() if p.requires_grad], lr=3e-3)
    policy.train()
    for _ in range(250):
        loss, _ = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.eval()
    coarse_labels, _ = policy.label_heatmaps(batch["position"], batch["position"])
    assert peaks_agree(policy.predict(batch).coarse_heatmaps, coarse_labels)
    prediction = policy.predict(batch, zoom_centre=batch["position"])
    _, fine_labels = policy.label_heatmaps(batch["position"], prediction.zoom_centre)
    assert torch.equal(prediction.fine_heatmaps.flatten(2).argmax(-1), fine_labels.flatten(2).argmax(-1))
    bins = quaternion_to_bins(batch["quaternion"].double().numpy())
    assert np.array_equal(prediction.rotation_bins.numpy(), bins)
    assert torch.equal(prediction.gripper_open, batch["gripper_open"])
    assert torch.equal(prediction.ignore_collisions, batch["ignore_collisions"])
    fine_pixel_m = 1.0 / config.resolution / config.zoom_factor  # the 1 m cube over 15 px, zoomed x4
    error = (prediction.position - batch["position"]).norm(dim=-1)
    assert error.max() < np.sqrt(3) * fine_pixel_m


def test_config_errors():
    with pytest.raises(ValueError, match="network: unknown"):
        KeyframeConfig(network="perceiver")
    with pytest.raises(ValueError, match="clip_weights"):
        KeyframeConfig(network="rvt2", language="clip")
    with pytest.raises(ValueError, match="policy 'rvt2': its config names the 'c2f_ram'"):
        KeyframePolicy("rvt2", KeyframeConfig(network="c2f_ram", **TINY))
    assert KeyframeConfig(network="rvt2", resolution=64, patch_size=8).splat_radius_px == 1  # cpu preset
    assert KeyframeConfig(network="rvt2").splat_radius_px == 2  # RVT-2's 224 px


@pytest.mark.parametrize("network", ["rvt2", "c2f_ram"])
def test_bf16_prediction_with_cached_weights_is_bit_identical(dataset, network, monkeypatch):
    """The cached bf16 weights (``Bf16Weights``) give what autocast's per-call casts give."""
    import contextlib

    from aloha_gpa.models.bf16_weights import Bf16Weights

    batch = batch_of(dataset, [0, 1])
    torch.manual_seed(0)
    policy = KeyframePolicy(network, KeyframeConfig(network=network, **TINY), bf16=True).eval()
    swaps = []
    original = Bf16Weights.swapped_in
    monkeypatch.setattr(Bf16Weights, "swapped_in", lambda self: swaps.append(1) or original(self))
    cached = policy.predict(batch)
    assert swaps  # the stages ran with the cached weights
    monkeypatch.setattr(Bf16Weights, "swapped_in", lambda self: contextlib.nullcontext())
    cast_per_call = policy.predict(batch)
    assert torch.equal(cached.fine_heatmaps, cast_per_call.fine_heatmaps)
    assert torch.equal(cached.position, cast_per_call.position)
