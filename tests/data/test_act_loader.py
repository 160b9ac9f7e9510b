"""ACT's own training loader reads our data folders: its file names, keys and statistics.

The helpers below re-implement the reading rules of ACT's ``utils.py`` (tonyzhaozh/act):

- ``EpisodicDataset.__getitem__`` opens ``os.path.join(dataset_dir, f"episode_{episode_id}.hdf5")``
  for episode ids drawn from ``range(num_episodes)``, reads ``root.attrs["sim"]``, takes the
  episode length from ``/action``'s shape, reads ``/observations/qpos``, ``/observations/qvel`` and
  ``/observations/images/{cam_name}`` at one step ``start_ts`` and the actions from ``start_ts`` on
  (sim episodes; real ones start one step earlier), zero-padded to the episode length;
- ``get_norm_stats`` reads qpos, qvel and action of every episode of ``range(num_episodes)``,
  stacks them (so every episode must have the same length), and takes the mean and torch's
  (unbiased) std over episodes and steps, the std clipped at 1e-2.
"""

import os

import h5py
import numpy as np
import pytest
import torch

from aloha_gpa.data import (
    DemoDataset,
    EpisodeFormatError,
    episode_files,
    folders,
    normalization_stats,
    read_episode,
    write_episode,
)
from aloha_gpa.data.chunk.stats import MIN_STD

from .conftest import synthetic_episode

ACT_STD_CLIP = 1e-2


def act_episode_path(dataset_dir, episode_id):
    """The file ACT opens for an episode id."""
    return os.path.join(dataset_dir, f"episode_{episode_id}.hdf5")


def act_item(dataset_dir, episode_id, start_ts, camera_names):
    """What ACT's EpisodicDataset reads for one item (raw: before its normalisation)."""
    with h5py.File(act_episode_path(dataset_dir, episode_id), "r") as root:
        is_sim = bool(root.attrs["sim"])
        action_shape = root["/action"].shape
        first = start_ts if is_sim else max(0, start_ts - 1)
        item = {
            "is_sim": is_sim,
            "qpos": root["/observations/qpos"][start_ts],
            "qvel": root["/observations/qvel"][start_ts],
            "images": np.stack([root[f"/observations/images/{cam}"][start_ts] for cam in camera_names]),
            "action": root["/action"][first:],
        }
    length = action_shape[0]
    padded = np.zeros(action_shape, dtype=np.float32)
    padded[: length - first] = item["action"]
    item["padded_action"] = padded
    item["is_pad"] = np.arange(length) >= length - first
    return item


def act_norm_stats(dataset_dir, num_episodes):
    """ACT's get_norm_stats (in float64): mean and unbiased std over episodes and steps, clipped."""
    qpos, action = [], []
    for episode_id in range(num_episodes):
        with h5py.File(act_episode_path(dataset_dir, episode_id), "r") as root:
            qpos.append(root["/observations/qpos"][()])
            root["/observations/qvel"][()]  # read too (and unused) by ACT
            action.append(root["/action"][()])
    stats = {}
    for name, values in (("qpos", qpos), ("action", action)):
        stacked = np.stack(values).astype(np.float64)  # ACT stacks: equal episode lengths
        stats[f"{name}_mean"] = stacked.mean(axis=(0, 1))
        stats[f"{name}_std"] = np.clip(stacked.std(axis=(0, 1), ddof=1), ACT_STD_CLIP, np.inf)
    return stats


def check_act_reads_folder(folder, num_episodes, camera_names, start_steps):
    """ACT's loader sees, file by file, what read_episode reads; returns the episodes read."""
    files = episode_files(folder)
    assert files == [folder / f"episode_{i}.hdf5" for i in range(num_episodes)]  # what ACT opens
    episodes = [read_episode(path) for path in files]
    for episode_id, episode in enumerate(episodes):
        for start_ts in start_steps:
            item = act_item(folder, episode_id, start_ts, camera_names)
            assert item["is_sim"] is True and episode.sim is True
            np.testing.assert_array_equal(item["qpos"], episode.qpos[start_ts])
            np.testing.assert_array_equal(item["qvel"], episode.qvel[start_ts])
            expected_images = np.stack([episode.images[cam][start_ts] for cam in camera_names])
            np.testing.assert_array_equal(item["images"], expected_images)
            np.testing.assert_array_equal(item["action"], episode.action[start_ts:])
            assert item["is_pad"].sum() == start_ts
    return files, episodes


def check_norm_stats_match(folder, files):
    """Our statistics are ACT's up to its unbiased std (and both clip at 1e-2)."""
    assert MIN_STD == ACT_STD_CLIP
    act, ours = act_norm_stats(folder, len(files)), normalization_stats(files)
    steps = sum(len(read_episode(path, cameras=())) for path in files)
    for name in ("qpos", "action"):
        np.testing.assert_allclose(ours[f"{name}_mean"], act[f"{name}_mean"], rtol=1e-12, atol=1e-12)
        population_std = act[f"{name}_std"] * np.sqrt((steps - 1) / steps)
        expected_std = np.maximum(population_std, MIN_STD)
        np.testing.assert_allclose(ours[f"{name}_std"], expected_std, rtol=1e-12, atol=0)


def test_acts_loader_reads_a_generated_folder(recorded):
    out, manifest = recorded
    camera_names = tuple(manifest["env"]["cameras"])  # ACT's camera_names for this task
    assert camera_names == ("top", "left_wrist")
    num_episodes = len(manifest["episodes"])
    assert num_episodes == 2
    files, episodes = check_act_reads_folder(out, num_episodes, camera_names, start_steps=(0, 123, 399))
    assert [e["file"] for e in manifest["episodes"]] == [path.name for path in files]
    assert {len(e) for e in episodes} == {400}  # ACT's get_norm_stats stacks the episodes
    check_norm_stats_match(out, files)

    # An ACT item and a DemoDataset item with ACT's chunk (the whole episode) agree.
    dataset = DemoDataset(files, chunk_size=400, cameras=camera_names)
    for episode_id, start_ts in ((0, 0), (1, 250)):
        item = act_item(out, episode_id, start_ts, camera_names)
        ours = dataset[400 * episode_id + start_ts]
        torch.testing.assert_close(ours["qpos"], torch.from_numpy(item["qpos"]))
        torch.testing.assert_close(ours["action"], torch.from_numpy(item["padded_action"]))
        assert ours["is_pad"].tolist() == item["is_pad"].tolist()
        assert torch.equal(ours["images"], torch.from_numpy(item["images"]).permute(0, 3, 1, 2))


def test_acts_loader_reads_written_episode_files(tmp_path):
    written = [synthetic_episode(length=12, seed=index) for index in range(3)]
    for index, episode in enumerate(written):
        write_episode(tmp_path / folders.episode_filename(index), episode)
    _, episodes = check_act_reads_folder(tmp_path, 3, ("top", "angle"), start_steps=(0, 5, 11))
    for episode, original in zip(episodes, written, strict=True):
        np.testing.assert_array_equal(episode.action, original.action)
        np.testing.assert_array_equal(episode.images["angle"], original.images["angle"])
    check_norm_stats_match(tmp_path, episode_files(tmp_path))


def write_folder(folder, names):
    """One synthetic episode per name, its seed the index in the name."""
    folder.mkdir()
    for name in names:
        index = folders.episode_index(name)
        write_episode(folder / name, synthetic_episode(length=6, cameras=("top",), size=(4, 4), seed=index))


@pytest.mark.parametrize("padded", [True, False], ids=["episode_000", "episode_0"])
def test_episode_files_come_in_index_order(tmp_path, padded):
    """Old zero-padded names still read; either naming lists episode_2 before episode_10."""
    indices = list(range(12))
    names = [f"episode_{i:03d}.hdf5" if padded else folders.episode_filename(i) for i in indices]
    folder = tmp_path / "episodes"
    write_folder(folder, reversed(names))
    files = episode_files(folder)
    assert [path.name for path in files] == names
    assert [folders.episode_index(path) for path in files] == indices
    assert [read_episode(path, cameras=()).info.seed for path in files] == indices
    assert files.index(folder / names[2]) < files.index(folder / names[10])
    if padded:  # ACT itself only finds its own names
        assert (folder / "episode_002.hdf5").is_file() and not os.path.exists(act_episode_path(folder, 2))
        with pytest.raises(FileNotFoundError):
            act_item(folder, 2, 0, ("top",))
    else:
        check_act_reads_folder(folder, 12, ("top",), start_steps=(0, 5))


def test_two_files_for_one_episode_are_an_error(tmp_path):
    folder = tmp_path / "mixed"
    write_folder(folder, ["episode_0.hdf5", "episode_1.hdf5", "episode_001.hdf5"])
    with pytest.raises(EpisodeFormatError, match="two files for episode 1"):
        episode_files(folder)
