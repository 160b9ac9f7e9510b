"""The episode file format: round trip, ACT compatibility and every bad-input class."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from aloha_gpa.data import EpisodeFormatError, folders, read_episode, summarize_episode, write_episode
from aloha_gpa.data.chunk import schema

from .conftest import assert_same_episode, synthetic_episode


@pytest.mark.parametrize("compression", folders.COMPRESSIONS)
def test_round_trip_is_bit_exact(tmp_path, compression):
    episode = synthetic_episode()
    path = write_episode(tmp_path / "e.hdf5", episode, compression=compression)
    back = read_episode(path)
    for key in ("qpos", "qvel", "action", "reward"):
        np.testing.assert_array_equal(getattr(back, key), getattr(episode, key))
        assert getattr(back, key).dtype == getattr(episode, key).dtype
    assert list(back.images) == list(episode.images)
    for camera, frames in episode.images.items():
        np.testing.assert_array_equal(back.images[camera], frames)
    info, original = back.info, episode.info
    np.testing.assert_array_equal(info.initial_env_state, original.initial_env_state)
    for arm in ("left", "right"):
        np.testing.assert_array_equal(info.grasp_steps[arm], original.grasp_steps[arm])
    fields = ("task", "control_hz", "seed", "physics", "success", "strict_success", "max_stage")
    assert [getattr(info, f) for f in fields] == [getattr(original, f) for f in fields]
    assert info.schema_version == schema.SCHEMA_VERSION and back.sim is True


def test_images_are_chunked_one_frame_per_chunk(episode_file):
    with h5py.File(episode_file) as file:
        assert file["/observations/images/top"].chunks == (1, 24, 32, 3)
        assert file["/observations/qpos"].dtype == np.float32


def test_max_stage_is_stored_under_the_historical_max_reward_attribute(episode_file):
    assert schema.ATTR_MAX_STAGE == "max_reward"
    with h5py.File(episode_file) as file:
        assert int(file.attrs["max_reward"]) == 4 and "max_stage" not in file.attrs
    assert read_episode(episode_file).info.max_stage == 4


def test_write_is_atomic_and_leaves_nothing_on_failure(tmp_path):
    episode = synthetic_episode()
    episode.images["top"] = np.zeros((12, 24, 32, 4), np.uint8)  # accepted by h5py ...
    path = tmp_path / folders.episode_filename(0)
    episode.qvel = object()  # ... but this is not an array: writing fails midway
    with pytest.raises(TypeError):
        write_episode(path, episode)
    assert list(tmp_path.iterdir()) == []


def write_act_file(path, length=10, size=(24, 32)):
    """What ACT's record_sim_episodes.py writes: only its keys, float32 default dtypes."""
    rng = np.random.default_rng(1)
    with h5py.File(path, "w", rdcc_nbytes=1024**2 * 2) as root:
        root.attrs["sim"] = True
        obs = root.create_group("observations")
        image = obs.create_group("images")
        image.create_dataset("top", (length, *size, 3), dtype="uint8", chunks=(1, *size, 3))
        obs.create_dataset("qpos", (length, 14), dtype="f4")
        obs.create_dataset("qvel", (length, 14), dtype="f4")
        root.create_dataset("action", (length, 14), dtype="f4")
        root["/observations/qpos"][...] = rng.normal(size=(length, 14))
        root["/observations/qvel"][...] = rng.normal(size=(length, 14))
        root["/action"][...] = rng.normal(size=(length, 14))
        root["/observations/images/top"][...] = rng.integers(0, 256, (length, *size, 3))


def act_loader_item(path, start_ts, camera_names=("top",)):
    """ACT's utils.EpisodicDataset.__getitem__ file access, verbatim in spirit (is_sim branch)."""
    with h5py.File(path, "r") as root:
        is_sim = root.attrs["sim"]
        episode_len = root["/action"].shape[0]
        qpos = root["/observations/qpos"][start_ts]
        image_dict = {cam: root[f"/observations/images/{cam}"][start_ts] for cam in camera_names}
        action = root["/action"][start_ts:] if is_sim else root["/action"][max(0, start_ts - 1) :]
    return episode_len, qpos, image_dict, action


def test_act_recorder_file_reads(tmp_path):
    path = tmp_path / "episode_0.hdf5"
    write_act_file(path)
    episode = read_episode(path)
    assert episode.info is None and episode.reward is None and len(episode) == 10
    length, qpos, images, action = act_loader_item(path, 4)
    assert length == len(episode)
    np.testing.assert_array_equal(qpos, episode.qpos[4])
    np.testing.assert_array_equal(images["top"], episode.images["top"][4])
    np.testing.assert_array_equal(action, episode.action[4:])


def test_our_file_reads_with_acts_loader(episode_file):
    episode = read_episode(episode_file)
    length, qpos, images, action = act_loader_item(episode_file, 7, ("top", "angle"))
    assert length == len(episode)
    np.testing.assert_array_equal(qpos, episode.qpos[7])
    np.testing.assert_array_equal(images["angle"], episode.images["angle"][7])
    np.testing.assert_array_equal(action, episode.action[7:])


def corrupt(path, how):
    with h5py.File(path, "a") as file:
        if how == "missing_qvel":
            del file["/observations/qvel"]
        elif how == "wrong_shape":
            del file["/action"]
            file["/action"] = np.zeros((12, 16), np.float32)
        elif how == "wrong_dtype":
            del file["/observations/images/top"]
            file["/observations/images/top"] = np.zeros((12, 24, 32, 3), np.float32)
        elif how == "wrong_length":
            del file["/observations/qpos"]
            file["/observations/qpos"] = np.zeros((11, 14), np.float32)
        elif how == "missing_attr":
            del file.attrs["seed"]


@pytest.mark.parametrize(
    ("how", "message"),
    [
        ("missing_qvel", r"/observations/qvel: expected a dataset, found nothing \(missing key\)"),
        ("wrong_shape", r"/action: expected shape \(T, 14\), found \(12, 16\)"),
        ("wrong_dtype", r"/observations/images/top: expected uint8 values, found float32"),
        ("wrong_length", r"/observations/qpos: expected episode length 12 \(as /action\), found length 11"),
        ("missing_attr", r"attrs\['seed'\]: expected our metadata attribute, found nothing"),
    ],
)
def test_bad_layout_names_file_and_field(episode_file, how, message):
    corrupt(episode_file, how)
    with pytest.raises(EpisodeFormatError, match=message) as error:
        read_episode(episode_file)
    assert str(error.value).startswith(str(episode_file)) and "\n" not in str(error.value)
    with pytest.raises(EpisodeFormatError, match=message):
        summarize_episode(episode_file)


def test_missing_non_hdf5_and_truncated_files(tmp_path, episode_file):
    with pytest.raises(EpisodeFormatError, match=r"missing\.hdf5: file not found"):
        read_episode(tmp_path / "missing.hdf5")
    text = tmp_path / "notes.hdf5"
    text.write_text("not hdf5")
    with pytest.raises(EpisodeFormatError, match=r"notes\.hdf5: not an HDF5 file"):
        read_episode(text)
    truncated = tmp_path / "truncated.hdf5"
    truncated.write_bytes(episode_file.read_bytes()[: episode_file.stat().st_size // 2])
    with pytest.raises(EpisodeFormatError, match=r"truncated\.hdf5: .*(truncated|corrupt)"):
        read_episode(truncated)


def test_unknown_camera_is_named(episode_file):
    with pytest.raises(EpisodeFormatError, match=r"images/wrist: expected a camera in the file"):
        read_episode(episode_file, cameras=("wrist",))


def test_cli_inspect_reports_and_fails_cleanly(tmp_path, episode_file):
    run = [sys.executable, "-m", "aloha_gpa.cli", "inspect"]
    good = subprocess.run([*run, str(episode_file.parent)], capture_output=True, text=True)
    assert good.returncode == 0, good.stderr
    assert "transfer_cube" in good.stdout and "1 episodes, 1 successful" in good.stdout
    corrupt(episode_file, "wrong_shape")
    bad = subprocess.run([*run, str(episode_file)], capture_output=True, text=True)
    assert bad.returncode == 1
    assert bad.stderr.strip().count("\n") == 0 and "Traceback" not in bad.stderr
    assert "/action: expected shape (T, 14), found (12, 16)" in bad.stderr


def test_streamed_episode_equals_the_whole_one_and_an_error_leaves_no_file(tmp_path):
    from aloha_gpa.data.chunk.episode import EpisodeWriter

    episode = synthetic_episode()
    whole = read_episode(write_episode(tmp_path / "whole.hdf5", episode))
    settings = {
        "steps": len(episode),
        "state_size": episode.qpos.shape[1],
        "action_size": episode.action.shape[1],
        "cameras": tuple(episode.images),
        "image_size": next(iter(episode.images.values())).shape[1:3],
    }
    with EpisodeWriter(tmp_path / "streamed.hdf5", **settings) as writer:
        for step in range(len(episode)):
            writer.write_frames(step, {camera: frames[step] for camera, frames in episode.images.items()})
        writer.finish(qpos=episode.qpos, qvel=episode.qvel, action=episode.action, reward=episode.reward,
                      info=episode.info)  # fmt: skip
    assert_same_episode(read_episode(tmp_path / "streamed.hdf5"), whole)
    with pytest.raises(RuntimeError), EpisodeWriter(tmp_path / "broken.hdf5", **settings) as writer:
        writer.write_frames(0, {camera: frames[0] for camera, frames in episode.images.items()})
        raise RuntimeError("the recording failed half way")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["streamed.hdf5", "whole.hdf5"]
