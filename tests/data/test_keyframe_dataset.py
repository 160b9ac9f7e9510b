"""Keyframe training samples: input/target pairs, task-uniform indexing, items, batching, file lists."""

import re
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from aloha_gpa.data import EpisodeFormatError
from aloha_gpa.data.keyframe.dataset import KeyframeDataset, fuse_point_cloud, keyframe_files, keyframe_pairs
from aloha_gpa.data.keyframe.episode import KeyframeEpisode, read_keyframe_episode
from aloha_gpa.geometry import SCENE_BOUNDS

TASKS = ("meat_off_grill", "push_buttons")  # the tasks of the keyframe_tasks fixture (conftest)
LOW, HIGH = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])


@pytest.fixture(scope="session")
def files(keyframe_tasks) -> list[Path]:
    return keyframe_files([keyframe_tasks])


@pytest.fixture(scope="session")
def dataset(files) -> KeyframeDataset:
    """Subsampling on: fewer points than the two cameras' in-bounds points."""
    return KeyframeDataset(files, max_points=1024)


def made_episode(length: int, keyframes: list[int], image_steps: list[int]) -> KeyframeEpisode:
    """An episode-like object with just the fields keyframe_pairs reads."""
    return KeyframeEpisode(
        path=Path("made.hdf5"),
        task="made",
        variation=0,
        seed=0,
        success=True,
        descriptions=("made",),
        env={},
        keyframe_steps=np.array(keyframes),
        keyframe_actions=np.zeros((len(keyframes), 9)),
        low_dim={"gripper_open": np.ones(length)},
        image_steps=np.array(image_steps),
        cameras=(),
    )


def rvt_replay_pairs(length: int, keyframes: list[int], every: int = 10) -> Counter:
    """RVT's ``fill_replay`` loop as its code reads (``rvt/utils/dataset.py``): every ``every``-th
    start frame ``i`` skips the keyframes at or before it, then ``_add_keypoints_to_replay`` adds
    (obs -> keyframe k) for k from there on, with ``obs = obs_tp1`` after each."""
    pairs: Counter = Counter()
    next_keypoint = 0
    for i in range(length - 1):
        if i % every != 0:
            continue
        while next_keypoint < len(keyframes) and i >= keyframes[next_keypoint]:
            next_keypoint += 1
        if next_keypoint == len(keyframes):
            break
        observation = i
        for k in range(next_keypoint, len(keyframes)):
            pairs[(observation, k)] += 1
            observation = keyframes[k]
    return pairs


def test_pairs_of_a_made_episode():
    """Chains from every 10th frame: each input with its next keyframe only; a keyframe's pair once per
    chain through it; a start frame without images (10) adds no pair of its own."""
    episode = made_episode(35, [7, 15, 34], [0, 7, 15, 20, 25, 30, 34])  # no images at frame 10
    expected = [(0, 0), (7, 1), (15, 2), (15, 2), (20, 2), (30, 2)]
    assert keyframe_pairs(episode) == expected
    assert keyframe_pairs(episode, every=5) == sorted([*expected, (7, 1), (15, 2), (15, 2), (25, 2)])
    with pytest.raises(ValueError, match=r"^every: expected >= 1, got 0$"):
        keyframe_pairs(episode, every=0)


@pytest.mark.parametrize(
    ("length", "keyframes", "every"),
    [(35, [7, 15, 34], 10), (120, [10, 11, 40, 41, 77, 119], 10), (61, [20, 30, 60], 10), (50, [3, 49], 7)],
)
def test_pairs_count_as_rvts_replay(length: int, keyframes: list[int], every: int):
    """Toy episodes with images at every frame: the same pairs, each as often, as RVT's replay loop
    (start frames on keyframes, adjacent keyframes and a last keyframe on the last frame included)."""
    episode = made_episode(length, keyframes, list(range(length)))
    assert Counter(keyframe_pairs(episode, every)) == rvt_replay_pairs(length, keyframes, every)


def test_pairs_of_recorded_episodes(files):
    """Inputs have images and precede their targets; every input's target is its next keyframe; the
    inputs are the chains' start frames (every 10th) and the keyframes but the last."""
    for path in files:
        episode = read_keyframe_episode(path)
        steps = episode.keyframe_steps.tolist()
        pairs = keyframe_pairs(episode)
        inputs = sorted({step for step, _ in pairs})
        assert set(inputs) <= set(episode.image_steps.tolist())
        for step, k in pairs:
            assert steps[k] > step and (k == 0 or steps[k - 1] <= step)
        assert {*steps[:-1], *range(0, steps[-1], 10)} == set(inputs)
        assert Counter(pairs) == rvt_replay_pairs(len(episode), steps)


def test_task_uniform_indexing(dataset):
    """Over one length each task is drawn equally often, and every item of each task at least once."""
    assert dataset.tasks == list(TASKS)
    sizes = [len(dataset.items[task]) for task in TASKS]
    assert len(dataset) == 2 * max(sizes) and sizes[0] != sizes[1]
    located = [dataset.locate(i) for i in range(len(dataset))]
    assert Counter(task for task, _ in located) == {0: max(sizes), 1: max(sizes)}
    for task, name in enumerate(TASKS):
        assert {item for t, item in located if t == task} == set(dataset.items[name])
    with pytest.raises(IndexError, match=rf"^index: {len(dataset)} out of range"):
        dataset.locate(len(dataset))


def test_plain_concatenation_without_task_uniform(files):
    concatenated = KeyframeDataset(files, task_uniform=False)
    items = [(t, item) for t, task in enumerate(TASKS) for item in concatenated.items[task]]
    assert [concatenated.locate(i) for i in range(len(concatenated))] == items


def test_items_are_deterministic_per_index(dataset, files):
    """Same index, same arrays (also in a second dataset); another seed subsamples differently."""
    again = KeyframeDataset(files, max_points=1024)
    for index in (0, 5, len(dataset) - 1):
        first, second, third = dataset[index], dataset[index], again[index]
        for key in first:
            if key == "description":
                assert first[key] == second[key] == third[key]
            else:
                torch.testing.assert_close(first[key], second[key], rtol=0, atol=0)
                torch.testing.assert_close(first[key], third[key], rtol=0, atol=0)
    other = KeyframeDataset(files, max_points=1024, seed=1)
    assert not torch.equal(dataset[0]["points"], other[0]["points"])


def test_cloud_is_in_bounds_masked_and_padded(dataset, files):
    """Subsampled to max_points inside the bounds; with room to spare, exactly the in-bounds points."""
    item = dataset[3]
    assert item["points"].shape == item["colors"].shape == (1024, 3) and item["mask"].shape == (1024,)
    assert item["points"].dtype == item["colors"].dtype == torch.float32 and item["mask"].dtype == torch.bool
    assert int(item["mask"].sum()) == 1024  # more than 1024 points were in bounds: subsampled
    points = item["points"].numpy()
    assert np.all(points >= LOW) and np.all(points <= HIGH)
    assert item["colors"].min() >= 0.0 and item["colors"].max() <= 1.0

    roomy = KeyframeDataset(files, max_points=16384)
    item = roomy[3]
    _, located = roomy.locate(3)
    frame = roomy.episodes[located.episode].frame(located.step)
    cloud = np.concatenate([frame["point_cloud"][c].reshape(-1, 3) for c in ("front", "wrist")])
    rgb = np.concatenate([frame["rgb"][c].reshape(-1, 3) for c in ("front", "wrist")])
    inside = np.isfinite(cloud).all(axis=1) & np.all((cloud >= LOW) & (cloud <= HIGH), axis=1)
    mask = item["mask"].numpy()
    assert 0 < mask.sum() == inside.sum() < 16384 and mask[: mask.sum()].all()
    np.testing.assert_array_equal(item["points"].numpy()[mask], cloud[inside])
    np.testing.assert_allclose(item["colors"].numpy()[mask], rgb[inside] / 255.0, rtol=1e-6)
    assert not item["points"][~item["mask"]].any() and not item["colors"][~item["mask"]].any()


def test_bounds_keep_exactly_the_points_the_float64_box_holds():
    """The float32 comparison keeps the same points as comparing in float64, at the bounds' own
    float32 neighbours too (the bounds are not float32 numbers)."""
    bounds = (-0.3, -0.5, 0.7, 0.7, 0.5, 1.7)
    low, high = np.array(bounds[:3]), np.array(bounds[3:])
    edges = np.concatenate([low, high]).astype(np.float32)
    near = np.concatenate(
        [np.nextafter(edges, np.float32(-np.inf)), edges, np.nextafter(edges, np.float32(np.inf))]
    )
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-1, 2, size=(4000, 3)).astype(np.float32)
    cloud[: 3 * len(near)] = rng.choice(near, size=(3 * len(near), 3))  # every axis at an edge's neighbour
    cloud[-5:] = np.nan
    observation = {"point_cloud": {"c": cloud}, "rgb": {"c": np.zeros((len(cloud), 3), np.uint8)}}
    fused = fuse_point_cloud(observation, ["c"], bounds, len(cloud), rng)
    with np.errstate(invalid="ignore"):
        inside = np.all((cloud.astype(np.float64) >= low) & (cloud.astype(np.float64) <= high), axis=1)
    assert 0 < inside[: 3 * len(near)].sum() < 3 * len(near)  # the edges cut both ways
    np.testing.assert_array_equal(fused["points"][fused["mask"]], cloud[inside])


def test_a_frame_reads_its_camera_matrices_once(files):
    """The matrices and far plane are read on the first frame and kept; every frame's are the file's."""
    episode = read_keyframe_episode(files[0])
    frames = [episode.frame(int(step)) for step in episode.image_steps[:3]]
    geometry = episode.geometry()
    assert episode.geometry() is geometry
    with h5py.File(files[0], "r") as file:
        for row, frame in enumerate(frames):
            for camera in episode.cameras:
                np.testing.assert_array_equal(
                    frame["extrinsics"][camera], file[f"frames/extrinsics/{camera}"][row]
                )
                np.testing.assert_array_equal(
                    frame["intrinsics"][camera], file[f"frames/intrinsics/{camera}"][()]
                )
        assert geometry.far == float(file["frames"].attrs["far"])


def test_labels_are_the_target_keyframe_action(dataset):
    """position, quaternion, flags, proprio, task and description come from the located episode."""
    descriptions = set()
    for index in range(0, len(dataset), 7):
        item = dataset[index]
        task, located = dataset.locate(index)
        episode = dataset.episodes[located.episode]
        action = episode.keyframe_actions[located.keyframe]
        np.testing.assert_array_equal(item["position"].numpy(), action[:3].astype(np.float32))
        np.testing.assert_array_equal(item["quaternion"].numpy(), action[3:7].astype(np.float32))
        assert item["gripper_open"].dtype == item["ignore_collisions"].dtype == torch.int64
        assert (int(item["gripper_open"]), int(item["ignore_collisions"])) == tuple(action[7:9])
        np.testing.assert_array_equal(
            item["proprio"].numpy(), episode.low_dim["low_dim_state"][located.step].astype(np.float32)
        )
        assert int(item["task"]) == task and dataset.tasks[task] == episode.task
        assert item["description"] in episode.descriptions
        descriptions.add(item["description"])
    assert len(descriptions) > 2  # sampled per item, not always the first


def test_default_collate_batches_items(dataset):
    """A forked worker batches two items: stacked tensors and a list of two descriptions."""
    loader = DataLoader(dataset, batch_size=2, num_workers=1, multiprocessing_context="fork")
    batch = next(iter(loader))
    shapes = {key: tuple(value.shape) for key, value in batch.items() if key != "description"}
    assert shapes == {
        "points": (2, 1024, 3),
        "colors": (2, 1024, 3),
        "mask": (2, 1024),
        "proprio": (2, 4),
        "position": (2, 3),
        "quaternion": (2, 4),
        "gripper_open": (2,),
        "ignore_collisions": (2,),
        "pending": (2,),
        "task": (2,),
    }
    assert batch["task"].tolist() == [0, 1]
    assert isinstance(batch["description"], list) and len(batch["description"]) == 2
    torch.testing.assert_close(batch["points"][1], dataset[1]["points"], rtol=0, atol=0)


def test_chosen_cameras_and_missing_cameras(files):
    """cameras=("front",) fuses one camera; a camera a file lacks is an error naming the file."""
    front = KeyframeDataset(files, cameras=("front",), max_points=16384)
    both = KeyframeDataset(files, max_points=16384)
    assert front.cameras == ("front",) and both.cameras == ("front", "wrist")
    assert front[0]["mask"].sum() < both[0]["mask"].sum()
    with pytest.raises(
        EpisodeFormatError, match=rf"^{re.escape(str(files[0]))}: cameras: .*missing \['left'\]"
    ):
        KeyframeDataset(files, cameras=("front", "left"))


def test_a_non_keyframe_file_is_an_error_naming_it(files, episode_file):
    with pytest.raises(EpisodeFormatError, match=rf"^{re.escape(str(episode_file))}: attrs\['format'\]"):
        KeyframeDataset([files[0], episode_file])


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"max_points": 0}, r"^max_points: expected >= 1, got 0$"),
        ({"bounds": (0, 0, 0, 1, 1)}, r"^bounds: expected"),
        ({"bounds": (1, 0, 0, 0, 1, 1)}, r"^bounds: expected"),
        ({"every": 0}, r"^every: expected >= 1"),
    ],
)
def test_bad_settings_are_errors_naming_them(files, settings, message):
    with pytest.raises(ValueError, match=message):
        KeyframeDataset(files, **settings)
    with pytest.raises(ValueError, match=r"^files: expected at least one"):
        KeyframeDataset([])


def test_keyframe_files_of_parent_and_task_folders(keyframe_tasks, files):
    """A parent folder, its task folders, or both (no duplicates), in folder then index order."""
    names = [path.relative_to(keyframe_tasks).as_posix() for path in files]
    assert names == [f"{task}/episode_{i}.hdf5" for task in TASKS for i in (0, 1)]
    assert keyframe_files([keyframe_tasks / task for task in TASKS]) == files
    assert keyframe_files([keyframe_tasks, keyframe_tasks / TASKS[1]]) == files
    assert keyframe_files([keyframe_tasks], tasks=[TASKS[1]]) == files[2:]


def test_keyframe_files_errors(keyframe_tasks, episode_file, tmp_path):
    """No keyframe file (an ALOHA episode does not count), an unknown task, a missing folder."""
    with pytest.raises(ValueError, match=r"^folders: no keyframe episode files \(episode_\*\.hdf5\) in "):
        keyframe_files([episode_file.parent])
    with pytest.raises(
        ValueError,
        match=r"^tasks: no episodes of \['close_jar'\]; tasks found: \['meat_off_grill', 'push_buttons'\]$",
    ):
        keyframe_files([keyframe_tasks], tasks=["meat_off_grill", "close_jar"])
    with pytest.raises(ValueError, match=r"^folders: .*absent is not a folder$"):
        keyframe_files([tmp_path / "absent"])
