"""Rerun recordings: written with RolloutLogger / log_episode / `aloha-gpa view --save`, read back."""

import io
from collections import defaultdict
from datetime import timedelta

import numpy as np
import pytest
from PIL import Image
from rerun.chunk import RrdReader

from aloha_gpa import cli
from aloha_gpa.data import Episode, EpisodeInfo, folders, write_episode
from aloha_gpa.envs.aloha.constants import JOINT_NAMES
from aloha_gpa.viz import RolloutLogger, log_episode, save_episode_recording

CAMERAS = ("top", "left_wrist")
SIZE = (12, 16)


def tiny_episode(length: int = 6) -> Episode:
    rng = np.random.default_rng(0)
    return Episode(
        qpos=rng.normal(size=(length, 14)).astype(np.float32),
        qvel=rng.normal(size=(length, 14)).astype(np.float32),
        action=rng.normal(size=(length, 14)).astype(np.float32),
        images={c: rng.integers(0, 256, (length, *SIZE, 3), dtype=np.uint8) for c in CAMERAS},
        reward=np.array([0, 1, 4, 2, 2, 3][:length], np.uint8),
        info=EpisodeInfo(
            task="insertion",
            control_hz=100,
            seed=7,
            physics="act2023",
            initial_env_state=np.zeros(14),
            success=True,
            strict_success=False,
            max_stage=4,
        ),
    )


def read_recording(path) -> dict[str, dict[str, list]]:
    """Entity path -> column -> values, concatenated over the entity's chunks in step order."""
    columns: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        for name, values in chunk.to_record_batch().to_pydict().items():
            columns[chunk.entity_path][name].extend(values)
    for entity in columns.values():
        if "step" in entity:
            order = np.argsort(entity["step"], kind="stable")
            for name, values in entity.items():
                entity[name] = [values[i] for i in order]
    return columns


def scalars(entity: dict[str, list]) -> np.ndarray:
    return np.array([values[0] for values in entity["Scalars:scalars"]])


def smooth_frames(length: int, offset: int) -> np.ndarray:
    """(length, H, W, 3) gradients that JPEG keeps close to the original, unlike noise."""
    rows, cols = np.meshgrid(np.arange(SIZE[0]), np.arange(SIZE[1]), indexing="ij")
    frames = [np.stack([rows * 8, cols * 8, rows + cols], -1) + 10 * step + offset for step in range(length)]
    return np.asarray(frames, np.uint8)


def log_rollouts(path, steps=(3, 4), **kwargs) -> list[dict]:
    """Two rollouts, the first with a predicted chunk at each step; returns what was logged."""
    rng = np.random.default_rng(1)
    logged = []
    with RolloutLogger(path, **kwargs) as logger:
        for index, length in enumerate(steps):
            logger.begin_episode(f"rollout_{index}", task="transfer_cube", control_hz=50, seed=index)
            frames = {c: smooth_frames(length, offset=50 * i + index) for i, c in enumerate(CAMERAS)}
            qpos = rng.normal(size=(length, 14))
            for step in range(length):
                logger.log_step(
                    step,
                    images={c: frames[c][step] for c in CAMERAS},
                    qpos=qpos[step],
                    action=qpos[step] + 0.1,
                    stage=step,
                    success=step == length - 1,
                    chunk=rng.normal(size=(5, 14)) if index == 0 else None,
                )
            logger.end_episode(success=True, strict_success=index == 1, max_stage=length - 1)
            logged.append({"frames": frames, "qpos": qpos})
    return logged


def test_rollout_logger_round_trip(tmp_path):
    path = tmp_path / "rollouts.rrd"
    logged = log_rollouts(path)
    assert [p.name for p in tmp_path.iterdir()] == ["rollouts.rrd"]  # the temporary file was renamed
    schema = RrdReader(path).store().schema()
    assert {column.name for column in schema.index_columns()} == {"step", "time"}
    entities = set(schema.entity_paths())
    data = read_recording(path)
    for index, length in enumerate((3, 4)):
        name = f"/rollout_{index}"
        expected = [f"{name}/{series}/{joint}" for series in ("qpos", "action") for joint in JOINT_NAMES]
        expected += [f"{name}/reward/stage", f"{name}/reward/success", f"{name}/info"]
        expected += [f"{name}/cameras/{camera}" for camera in CAMERAS]
        assert set(expected) <= entities
        assert (f"{name}/chunk" in entities) == (index == 0)
        for entity in expected[:-3] + [f"{name}/reward/stage"]:
            assert data[entity]["step"] == list(range(length)), entity
            assert data[entity]["time"] == [timedelta(seconds=step / 50) for step in range(length)]
        qpos = np.column_stack([scalars(data[f"{name}/qpos/{joint}"]) for joint in JOINT_NAMES])
        np.testing.assert_array_equal(qpos, logged[index]["qpos"])
        np.testing.assert_allclose(scalars(data[f"{name}/action/right_gripper"]), qpos[:, 13] + 0.1)
        np.testing.assert_array_equal(scalars(data[f"{name}/reward/stage"]), np.arange(length))
        assert scalars(data[f"{name}/reward/success"]).tolist() == [0.0] * (length - 1) + [1.0]
        for camera in CAMERAS:
            images = data[f"{name}/cameras/{camera}"]
            assert images["EncodedImage:media_type"] == [["image/jpeg"]] * length
            decoded = np.asarray(Image.open(io.BytesIO(bytes(images["EncodedImage:blob"][-1][0]))))
            assert decoded.shape == (*SIZE, 3)
            original = logged[index]["frames"][camera][-1].astype(int)
            assert np.abs(decoded.astype(int) - original).mean() < 4  # lossy, yet the same picture
        info = data[f"{name}/info"]
        assert info["task"] == [["transfer_cube"]] and info["seed"] == [[index]]
        assert info["control_hz"] == [[50]] and info["strict_success"] == [[index == 1]]
        assert info["success"] == [[True]] and info["max_stage"] == [[length - 1]]
    chunk = data["/rollout_0/chunk"]
    assert chunk["step"] == [0, 1, 2]
    assert chunk["LineStrips2D:labels"][0] == list(JOINT_NAMES)
    strips = np.array(chunk["LineStrips2D:strips"][0])  # (14 joints, 5 steps ahead, (s ahead, value))
    assert strips.shape == (14, 5, 2)
    np.testing.assert_allclose(strips[0, :, 0], np.arange(5) / 50, rtol=1e-6)


def test_raw_images_when_jpeg_is_off(tmp_path):
    path = tmp_path / "raw.rrd"
    logged = log_rollouts(path, steps=(2,), jpeg_quality=None)
    images = read_recording(path)["/rollout_0/cameras/top"]
    assert "EncodedImage:blob" not in images
    assert images["Image:format"][0][0]["height"] == SIZE[0]
    assert images["Image:format"][0][0]["width"] == SIZE[1]
    raw = np.array(images["Image:buffer"][1][0], np.uint8).reshape(*SIZE, 3)
    np.testing.assert_array_equal(raw, logged[0]["frames"]["top"][1])


def test_error_discards_the_file(tmp_path):
    path = tmp_path / "broken.rrd"
    with pytest.raises(ZeroDivisionError), RolloutLogger(path) as logger:
        logger.begin_episode("rollout", task="insertion", control_hz=50, seed=0)
        1 / 0  # noqa: B018
    assert list(tmp_path.iterdir()) == []


def test_log_step_needs_an_episode(tmp_path):
    with RolloutLogger(tmp_path / "empty.rrd") as logger, pytest.raises(RuntimeError, match="begin_episode"):
        logger.log_step(0, images={}, qpos=np.zeros(14), action=np.zeros(14), stage=0, success=False)


def test_log_episode(tmp_path):
    episode = tiny_episode()
    path = tmp_path / "demo.rrd"
    with RolloutLogger(path) as logger:
        log_episode(episode, logger, "demo")
    data = read_recording(path)
    assert data["/demo/qpos/left_elbow"]["step"] == list(range(len(episode)))
    assert data["/demo/qpos/left_elbow"]["time"][-1] == timedelta(seconds=0.05)  # 100 Hz
    np.testing.assert_array_equal(scalars(data["/demo/action/right_waist"]), episode.action[:, 7])
    np.testing.assert_array_equal(scalars(data["/demo/reward/stage"]), episode.reward)
    assert scalars(data["/demo/reward/success"]).tolist() == [0, 0, 1, 1, 1, 1]  # stage 4 reached once
    for camera in CAMERAS:
        assert len(data[f"/demo/cameras/{camera}"]["EncodedImage:blob"]) == len(episode)
    assert "/demo/chunk" not in data
    assert data["/demo/info"]["task"] == [["insertion"]]


def test_view_save(tmp_path, capsys):
    episode_path = write_episode(tmp_path / folders.episode_filename(3), tiny_episode())
    assert episode_path.name == "episode_3.hdf5"  # ACT's file names
    out = tmp_path / "episode.rrd"
    assert cli.main(["view", str(episode_path), "--save", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}"
    data = read_recording(out)
    assert len(data["/episode_3/cameras/left_wrist"]["step"]) == 6
    assert data["/episode_3/info"]["max_stage"] == [[4]]  # the file's max_stage survives the round trip
    assert save_episode_recording(episode_path, tmp_path / "again.rrd").exists()


@pytest.mark.parametrize("make", ["missing", "not hdf5"])
def test_view_bad_input(tmp_path, capsys, make):
    path = tmp_path / folders.episode_filename(0)
    if make == "not hdf5":
        path.write_text("not an episode")
    assert cli.main(["view", str(path), "--save", str(tmp_path / "out.rrd")]) == 1
    error = capsys.readouterr().err
    assert error.startswith("aloha-gpa: error: ") and error.count("\n") == 1
    assert ("file not found" if make == "missing" else "not an HDF5 file") in error
    assert not (tmp_path / "out.rrd").exists()
