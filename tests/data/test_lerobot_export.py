"""``aloha-gpa export-lerobot``: the LeRobotDataset v3.0 folder written from a real ALOHA recording."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import av
import h5py
import imageio_ffmpeg
import numpy as np
import pyarrow.parquet as pq
import pytest
import rerun as rr

from aloha_gpa.cli import main
from aloha_gpa.data import read_episode
from aloha_gpa.data.keyframe.episode import FORMAT
from aloha_gpa.data.lerobot import export as export
from aloha_gpa.envs.aloha.constants import JOINT_NAMES

RERUN = Path(sys.executable).parent / "rerun"
VIDEO_TOLERANCE = 12.0
"""Mean absolute pixel difference (of 255) allowed between decoded and recorded frames: H.264 at
CRF 30 in yuv420p on the fixture's tiny 24x32 frames (measured 5.6 for top, 9.3 for left_wrist)."""


@pytest.fixture(scope="module")
def exported(recorded, tmp_path_factory):
    """The `recorded` fixture (two 400-step transfer-cube demos, cameras top and left_wrist) exported."""
    folder, _ = recorded
    out = tmp_path_factory.mktemp("lerobot") / "dataset"
    summary = export.export_lerobot(folder, out, show_progress=False)
    episodes = [read_episode(path) for path in sorted(folder.glob("episode_*.hdf5"))]
    return out, summary, episodes


def test_info_json_fields_and_totals(exported):
    out, summary, episodes = exported
    info = json.loads((out / "meta" / "info.json").read_text())
    frames = sum(len(e) for e in episodes)
    assert (summary.episodes, summary.frames, summary.cameras) == (2, frames, ("top", "left_wrist"))
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "aloha" and info["fps"] == 50
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, frames, 1)
    assert info["splits"] == {"train": "0:2"} and info["chunks_size"] == 1000
    assert (info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (100, 200)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    features = info["features"]
    for key in ("observation.state", "action"):
        assert features[key] == {"dtype": "float32", "shape": [14], "names": list(JOINT_NAMES)}
    for camera in ("top", "left_wrist"):
        video = features[f"observation.images.{camera}"]
        assert video["dtype"] == "video" and video["shape"] == [24, 32, 3]
        assert video["names"] == ["height", "width", "channels"]
        assert video["info"]["video.codec"] == "h264" and video["info"]["video.pix_fmt"] == "yuv420p"
        assert (video["info"]["video.fps"], video["info"]["has_audio"]) == (50, False)
    assert features["timestamp"] == {"dtype": "float32", "shape": [1], "names": None}
    for key in ("frame_index", "episode_index", "index", "task_index"):
        assert features[key] == {"dtype": "int64", "shape": [1], "names": None}
    assert features["next.reward"]["dtype"] == "float32" and "next.done" not in features
    assert not list(out.parent.glob(".*tmp-*")), "the temporary folder is left behind"


def test_frames_equal_the_hdf5_arrays(exported):
    out, _, episodes = exported
    table = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert table.schema.field("observation.state").type.value_type == "float"
    data = table.to_pydict()
    np.testing.assert_array_equal(
        np.array(data["observation.state"], np.float32), np.concatenate([e.qpos for e in episodes])
    )
    np.testing.assert_array_equal(
        np.array(data["action"], np.float32), np.concatenate([e.action for e in episodes])
    )
    np.testing.assert_array_equal(data["next.reward"], np.concatenate([e.reward for e in episodes]))
    frame_index = np.concatenate([np.arange(len(e)) for e in episodes])
    np.testing.assert_array_equal(data["frame_index"], frame_index)
    np.testing.assert_array_equal(data["episode_index"], np.repeat([0, 1], [len(e) for e in episodes]))
    np.testing.assert_array_equal(data["index"], np.arange(len(frame_index)))
    np.testing.assert_allclose(data["timestamp"], frame_index / 50, atol=1e-6)
    assert set(data["task_index"]) == {0}


def test_episodes_and_tasks_metadata(exported):
    out, _, episodes = exported
    rows = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    sentence = export.TASK_SENTENCES["transfer_cube"]
    start = 0
    for index, (row, episode) in enumerate(zip(rows, episodes, strict=True)):
        assert (row["episode_index"], row["length"], row["tasks"]) == (index, len(episode), [sentence])
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (start, start + len(episode))
        assert (row["data/chunk_index"], row["data/file_index"]) == (0, 0)
        for camera in ("top", "left_wrist"):
            key = f"videos/observation.images.{camera}"
            assert (row[f"{key}/chunk_index"], row[f"{key}/file_index"]) == (0, 0)
            assert row[f"{key}/from_timestamp"] == pytest.approx(start / 50)
            assert row[f"{key}/to_timestamp"] == pytest.approx((start + len(episode)) / 50)
        np.testing.assert_allclose(row["stats/action/mean"], episode.action.mean(axis=0), rtol=1e-5)
        assert np.shape(row["stats/observation.images.top/mean"]) == (3, 1, 1)
        start += len(episode)
    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    assert tasks.to_pydict() == {"task_index": [0], "__index_level_0__": [sentence]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]


def test_stats_equal_numpy(exported):
    out, _, episodes = exported
    stats = json.loads((out / "meta" / "stats.json").read_text())
    for key, attribute in (("observation.state", "qpos"), ("action", "action")):
        values = np.concatenate([getattr(e, attribute) for e in episodes]).astype(np.float64)
        np.testing.assert_array_equal(stats[key]["min"], values.min(axis=0))
        np.testing.assert_array_equal(stats[key]["max"], values.max(axis=0))
        np.testing.assert_allclose(stats[key]["mean"], values.mean(axis=0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(stats[key]["std"], values.std(axis=0), rtol=1e-5, atol=1e-9)
        assert stats[key]["count"] == [len(values)]
        for quantile in ("q01", "q10", "q50", "q90", "q99"):
            assert np.shape(stats[key][quantile]) == (14,)
    frames = np.concatenate([e.images["top"] for e in episodes]) / 255.0
    image = {name: np.array(value) for name, value in stats["observation.images.top"].items()}
    assert image["mean"].shape == (3, 1, 1) and image["q50"].shape == (3, 1, 1)
    assert 0 <= image["min"].min() <= image["max"].max() <= 1
    np.testing.assert_allclose(image["mean"].ravel(), frames.mean(axis=(0, 1, 2)), atol=0.02)
    assert stats["index"]["max"] == [sum(len(e) for e in episodes) - 1]


@pytest.mark.parametrize("camera", ["top", "left_wrist"])
def test_videos_decode_to_the_recorded_frames(exported, camera):
    """PyAV reads each mp4 as LeRobot's encoder writes them: H.264, yuv420p, a keyframe every two
    frames, one frame per control step at the episode's timestamps, pixels within the tolerance."""
    out, _, episodes = exported
    path = out / "videos" / f"observation.images.{camera}" / "chunk-000" / "file-000.mp4"
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        frames = list(container.decode(stream))
    decoded = np.stack([frame.to_ndarray(format="rgb24") for frame in frames])
    recorded = np.concatenate([e.images[camera] for e in episodes])
    assert decoded.shape == recorded.shape
    np.testing.assert_allclose(
        [float(frame.time) for frame in frames], np.arange(len(frames)) / 50, atol=1e-6
    )
    assert [frame.key_frame for frame in frames[:6]] == [True, False, True, False, True, False]
    start = 0
    for episode in episodes:  # each episode's segment, as its from/to timestamps place it
        segment = decoded[start : start + len(episode)].astype(float)
        assert np.abs(segment - episode.images[camera]).mean() < VIDEO_TOLERANCE
        start += len(episode)


@pytest.mark.skipif(not RERUN.exists(), reason="no rerun executable beside the venv's python")
def test_rerun_opens_the_export(exported, tmp_path, monkeypatch):
    """Rerun's own LeRobot importer (what `rerun OUT` runs) reads the export: state, action, reward,
    task and the camera videos of both episodes, into a recording `rerun rrd verify` accepts."""
    out, _, _ = exported
    tools = tmp_path / "bin"  # Rerun transcodes the H.264 stream with an `ffmpeg` on PATH
    tools.mkdir()
    (tools / "ffmpeg").symlink_to(imageio_ffmpeg.get_ffmpeg_exe())
    monkeypatch.setenv("PATH", f"{tools}{os.pathsep}{os.environ['PATH']}")
    recording = tmp_path / "export.rrd"
    stream = rr.RecordingStream("lerobot_export_check")
    stream.save(recording)
    stream.log_file_from_path(out)
    stream.flush()
    stream.disconnect()
    stats = subprocess.run([RERUN, "rrd", "stats", recording], capture_output=True, text=True, timeout=120)
    section = stats.stdout.split("Num chunks per entity")[1].split("Num chunks per index")[0]
    entities = {line.split(":")[0] for line in section.splitlines() if line.startswith("/")}
    expected = {"/action", "/observation.state", "/next.reward", "/task"}
    assert expected | {f"/observation.images.{c}" for c in ("top", "left_wrist")} <= entities, stats.stdout
    verified = subprocess.run(
        [RERUN, "rrd", "verify", recording], capture_output=True, text=True, timeout=120
    )
    assert verified.returncode == 0, verified.stdout + verified.stderr


def test_files_roll_over_at_their_size_limits(recorded, tmp_path):
    folder, _ = recorded
    out = tmp_path / "small_files"
    export.export_lerobot(folder, out, data_file_size_mb=1e-6, video_file_size_mb=1e-6, show_progress=False)
    rows = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [row["data/file_index"] for row in rows] == [0, 1]
    key = "videos/observation.images.top"
    assert [(row[f"{key}/file_index"], row[f"{key}/from_timestamp"]) for row in rows] == [(0, 0), (1, 0)]
    assert (out / "data" / "chunk-000" / "file-001.parquet").is_file()
    assert (out / "videos" / "observation.images.top" / "chunk-000" / "file-001.mp4").is_file()


def one_line_error(capsys, arguments):
    assert main(["export-lerobot", *map(str, arguments)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("aloha-gpa: error: ") and err.count("\n") == 1, err
    return err


def write_keyframe_file(path):
    """A file tagged as a Panda keyframe episode (the tag is all the exporter looks at first)."""
    with h5py.File(path, "w") as file:
        file.attrs["format"] = FORMAT


def test_bad_inputs_give_one_line_errors(recorded, exported, tmp_path, capsys):
    folder, _ = recorded
    out, _, _ = exported
    assert f"{out}: already exists and is not empty" in one_line_error(capsys, [folder, out])
    empty = tmp_path / "empty"
    empty.mkdir()
    err = one_line_error(capsys, [empty, tmp_path / "a"])
    assert f"{empty}: expected at least 1 episode_*.hdf5" in err
    panda = tmp_path / "panda"
    panda.mkdir()
    write_keyframe_file(panda / "episode_0.hdf5")
    err = one_line_error(capsys, [panda, tmp_path / "b"])
    assert f"{panda}: a Panda keyframe recording, not exported: " in err and "only at the frames" in err
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(folder / "episode_0.hdf5", mixed / "episode_0.hdf5")
    write_keyframe_file(mixed / "episode_1.hdf5")
    assert f"{mixed}: mixes Panda keyframe episodes" in one_line_error(capsys, [mixed, tmp_path / "c"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "mixed", "panda"]


def test_a_failure_midway_leaves_neither_out_nor_a_temporary_folder(recorded, tmp_path, monkeypatch):
    folder, _ = recorded
    real = export.read_episode

    def failing(path, cameras=None):
        if path.name == "episode_1.hdf5":
            raise OSError("disk gone")
        return real(path, cameras=cameras)

    monkeypatch.setattr(export, "read_episode", failing)
    with pytest.raises(OSError, match="disk gone"):
        export.export_lerobot(folder, tmp_path / "out", show_progress=False)
    assert list(tmp_path.iterdir()) == []


def test_the_cli_writes_the_dataset(recorded, tmp_path, capsys):
    folder, _ = recorded
    assert main(["export-lerobot", str(folder), str(tmp_path / "out")]) == 0
    assert "wrote 2 episodes (800 frames; videos of top, left_wrist)" in capsys.readouterr().out
    assert (tmp_path / "out" / "meta" / "info.json").is_file()
