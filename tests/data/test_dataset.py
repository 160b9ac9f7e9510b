"""Datasets: chunks and padding, memory strategies, splits, grasp labels, normalisation stats."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from aloha_gpa.data import (
    DemoDataset,
    GraspDataset,
    GripperKinematics,
    episode_files,
    folders,
    normalization_stats,
    read_episode,
    split_episodes,
    write_episode,
)
from aloha_gpa.data.chunk.stats import MIN_STD
from aloha_gpa.models import Normalizer

from .conftest import synthetic_episode


def episode_paths(recorded):
    out, _ = recorded
    return episode_files(out)


def test_chunks_and_padding_at_episode_end(recorded):
    paths = episode_paths(recorded)
    dataset = DemoDataset(paths, chunk_size=50, cameras=("left_wrist", "top"))
    episode = read_episode(paths[1])
    assert len(dataset) == 800
    item = dataset[400 + 370]  # episode 1, t = 370: 30 real actions, 20 padded
    assert item["episode"] == 1 and item["t"] == 370
    torch.testing.assert_close(item["action"][:30], torch.from_numpy(episode.action[370:]))
    assert torch.all(item["action"][30:] == 0)
    assert item["is_pad"].tolist() == [False] * 30 + [True] * 20
    torch.testing.assert_close(item["qpos"], torch.from_numpy(episode.qpos[370]))
    assert item["images"].dtype == torch.uint8 and item["images"].shape == (2, 3, 24, 32)
    top = torch.from_numpy(episode.images["top"][370]).permute(2, 0, 1)
    assert torch.equal(item["images"][1], top)
    assert not dataset[0]["is_pad"].any()


def test_memory_and_lazy_strategies_agree_and_report(recorded):
    paths = episode_paths(recorded)
    memory = DemoDataset(paths, chunk_size=10, input_size=(12, 16), in_memory=True)
    lazy = DemoDataset(paths, chunk_size=10, input_size=(12, 16), in_memory=False)
    auto_small = DemoDataset(paths, chunk_size=10)
    auto_big = DemoDataset(paths, chunk_size=10, memory_budget=1000)
    assert (memory.frames.strategy, lazy.frames.strategy) == ("memory", "lazy")
    assert (auto_small.frames.strategy, auto_big.frames.strategy) == ("memory", "lazy")
    assert memory.frames.memory_bytes == 800 * 3 * 12 * 16 and lazy.frames.memory_bytes == 0
    assert "in memory (0 MB)" in memory.describe() and "read lazily" in lazy.describe()
    for index in (0, 399, 555):
        a, b = memory[index], lazy[index]
        assert a["images"].shape == (1, 3, 12, 16)
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_lazy_loading_in_dataloader_workers(recorded):
    dataset = DemoDataset(episode_paths(recorded), chunk_size=5, in_memory=False)
    loader = DataLoader(dataset, batch_size=16, num_workers=2, shuffle=False)
    batches = list(loader)
    images = torch.cat([b["images"] for b in batches])
    assert images.shape == (800, 1, 3, 24, 32)
    assert torch.equal(images[123], dataset[123]["images"])


def test_missing_camera_is_reported(recorded):
    with pytest.raises(ValueError, match=r"images/angle: expected camera 'angle'"):
        DemoDataset(episode_paths(recorded), chunk_size=5, cameras=("angle",))


def test_split_is_seeded_disjoint_and_complete(tmp_path):
    paths = [tmp_path / folders.episode_filename(i) for i in range(10)]
    train, val = split_episodes(paths, val_fraction=0.2, seed=3)
    assert (train, val) == split_episodes(list(reversed(paths)), val_fraction=0.2, seed=3)
    assert len(val) == 2 and not set(train) & set(val) and sorted(train + val) == sorted(paths)
    assert split_episodes(paths, val_fraction=0.2, seed=4)[1] != val
    assert len(split_episodes(paths[:2], val_fraction=0.01)[1]) == 1


def test_normalizer_statistics_and_round_trip(tmp_path):
    paths = []
    for seed in range(3):
        episode = synthetic_episode(seed=seed)
        episode.qpos[:, 3] = 0.25  # a constant joint: its std is clipped, not zero
        paths.append(write_episode(tmp_path / folders.episode_filename(seed), episode))
    normalizer = Normalizer.from_stats(normalization_stats(paths))
    qpos = np.concatenate([read_episode(p, cameras=()).qpos for p in paths])
    np.testing.assert_allclose(normalizer.qpos_mean.numpy(), qpos.mean(0), rtol=1e-5, atol=1e-6)
    assert normalizer.qpos_std[3] == pytest.approx(MIN_STD)
    restored = Normalizer.identity(14, 14)
    restored.load_state_dict(normalizer.state_dict())
    action = torch.randn(4, 14)
    torch.testing.assert_close(restored.unnormalize_action(restored.normalize_action(action)), action)
    normalized = restored.normalize_qpos(torch.from_numpy(qpos))
    torch.testing.assert_close(normalized.mean(0), torch.zeros(14), atol=1e-5, rtol=0)


def test_grasp_labels(recorded):
    paths = episode_paths(recorded)
    dataset = GraspDataset(paths)
    episode = read_episode(paths[0], cameras=())
    right, left = int(episode.info.grasp_steps["right"][0]), int(episode.info.grasp_steps["left"][0])
    assert right < left
    assert len(dataset) == 2 * (left + 1)  # frames after both grasps carry no label
    kinematics = GripperKinematics()
    early, middle = dataset[0], dataset[right + 1]
    assert early["valid"].tolist() == [True, True] and middle["valid"].tolist() == [True, False]
    expected_right = kinematics.gripper_pose(episode.qpos[right], "right")
    expected_left = kinematics.gripper_pose(episode.qpos[left], "left")
    torch.testing.assert_close(early["pose"][1], torch.tensor(expected_right, dtype=torch.float32))
    torch.testing.assert_close(middle["pose"][0], torch.tensor(expected_left, dtype=torch.float32))
    assert torch.all(middle["pose"][1] == 0)
    assert early["images"].shape == (1, 3, 24, 32)


def test_split_keeps_index_order_with_acts_names():
    """ACT's unpadded names (episode_10 sorts before episode_3 as text) split like padded ones."""
    new = [Path("/d") / folders.episode_filename(i) for i in range(12)]
    old = [Path("/d") / f"episode_{i:03d}.hdf5" for i in range(12)]
    for split_new, split_old in zip(
        split_episodes(new, val_fraction=0.2, seed=0),
        split_episodes(old, val_fraction=0.2, seed=0),
        strict=True,
    ):
        indices = [folders.episode_index(p) for p in split_new]
        assert indices == [folders.episode_index(p) for p in split_old]
        assert indices == sorted(indices)
