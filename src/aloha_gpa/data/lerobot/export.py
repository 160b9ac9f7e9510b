"""Export an ALOHA recording folder as a LeRobotDataset in the v3.0 layout (lerobot 0.4.x).

LeRobot cannot be installed beside our pins, so the layout is written here. What goes where::

    meta/info.json                              version, fps, totals, path templates, features
    meta/stats.json                             per feature: min, max, mean, std, count, q01..q99
    meta/tasks.parquet                          task sentence (the index) -> task_index
    meta/episodes/chunk-000/file-000.parquet    one row per episode: length, where its frames
                                                and video segments lie, its own stats
    data/chunk-CCC/file-FFF.parquet             one row per frame: state, action, indices
    videos/observation.images.<camera>/chunk-CCC/file-FFF.mp4
                                                all episodes back to back (H.264, yuv420p)

A new data or video file starts once the current one has reached its size limit (the
``*_files_size_in_mb`` of info.json), so a file may pass the limit by at most one episode.
Frames stream from the HDF5 files to the encoders one episode and one camera at a time: memory
does not grow with the number of episodes. Image stats are per channel, in [0, 1], over an
evenly spaced sample of each episode's frames (shape (3, 1, 1)), as LeRobot computes them; the
dataset's stats combine the episodes' (exact min, max, mean, std; count-weighted quantiles).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import imageio_ffmpeg
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from aloha_gpa.data.chunk.episode import Episode, read_episode, summarize_episode
from aloha_gpa.data.chunk.recordings import episode_files, read_recording
from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.data.keyframe.episode import is_keyframe_file
from aloha_gpa.data.lerobot.format import CODEBASE_VERSION, TASK_SENTENCES, video_key
from aloha_gpa.envs.aloha.constants import JOINT_NAMES
from aloha_gpa.files import write_json

ROBOT_TYPE = "aloha"
CHUNKS_SIZE = 1000
"""Files per chunk folder."""
DATA_FILE_SIZE_MB = 100
VIDEO_FILE_SIZE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
VIDEO_CODEC, PIXEL_FORMAT, KEYFRAME_INTERVAL, CRF = "libx264", "yuv420p", 2, 30
"""LeRobot's encoder settings (its default codec is AV1; H.264 is what imageio-ffmpeg ships)."""
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@dataclass(frozen=True)
class Source:
    """A checked ALOHA recording: its episode files, rate, task and cameras."""

    folder: Path
    files: list[Path]
    fps: int
    task: str
    cameras: tuple[str, ...]
    image_size: tuple[int, int]
    has_reward: bool


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_lerobot` wrote."""

    out: Path
    episodes: int
    frames: int
    cameras: tuple[str, ...]


def _keyframe_error(folder: Path, files: list[Path], keyframe: list[Path]) -> EpisodeFormatError:
    if len(keyframe) < len(files):
        other = next(path for path in files if path not in keyframe)
        return EpisodeFormatError(
            f"{folder}: mixes Panda keyframe episodes ({keyframe[0].name}) with ALOHA episodes "
            f"({other.name}); expected one ALOHA recording"
        )
    return EpisodeFormatError(
        f"{folder}: a Panda keyframe recording, not exported: its episodes store camera images only "
        "at the frames listed in frames/steps (keyframes, the first frame and every Nth frame) and "
        "actions only at keyframes, whereas a LeRobotDataset needs images and an action at every frame; "
        "expected an ALOHA recording (aloha-gpa generate --task transfer_cube|insertion)"
    )


def read_source(folder: str | os.PathLike) -> Source:
    """Check that ``folder`` is one ALOHA recording (same task, rate, cameras and image size in
    every episode) that can be exported, with a one-line error naming the file otherwise."""
    folder = Path(folder)
    files = episode_files(folder)
    if keyframe := [path for path in files if is_keyframe_file(path)]:
        raise _keyframe_error(folder, files, keyframe)
    env = read_recording(folder, minimum=1).env
    summaries = [summarize_episode(path) for path in files]
    first = summaries[0]
    for summary in summaries:
        found = (summary.cameras, summary.image_size)
        if found != (first.cameras, first.image_size):
            raise EpisodeFormatError(
                f"{summary.path}: cameras {list(summary.cameras)} at {summary.image_size}; expected "
                f"{list(first.cameras)} at {first.image_size} as in {first.path.name} (mixed folder?)"
            )
        if summary.info and (summary.info.task, summary.info.control_hz) != (env.task, env.control_hz):
            raise EpisodeFormatError(
                f"{summary.path}: task {summary.info.task} at {summary.info.control_hz} Hz; expected "
                f"{env.task} at {env.control_hz} Hz as the recording says (mixed folder?)"
            )
    if not first.cameras:
        raise EpisodeFormatError(f"{first.path}: no camera images; expected at least one camera")
    if any(side % 2 for side in first.image_size):
        raise EpisodeFormatError(
            f"{first.path}: image size {first.image_size}; expected even sides (H.264 in yuv420p)"
        )
    has_reward = read_episode(files[0], cameras=()).reward is not None
    return Source(folder, files, env.control_hz, env.task, first.cameras, first.image_size, has_reward)


def features(source: Source) -> dict[str, dict[str, Any]]:
    """info.json's ``features``: state, action, one video per camera, reward if recorded, indices."""
    height, width = source.image_size
    video_info = {
        "video.height": height,
        "video.width": width,
        "video.codec": "h264",
        "video.pix_fmt": PIXEL_FORMAT,
        "video.is_depth_map": False,
        "video.fps": source.fps,
        "video.channels": 3,
        "has_audio": False,
    }
    joints = {"dtype": "float32", "shape": [len(JOINT_NAMES)], "names": list(JOINT_NAMES)}
    result: dict[str, dict[str, Any]] = {"observation.state": joints, "action": dict(joints)}
    for camera in source.cameras:
        result[video_key(camera)] = {
            "dtype": "video",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
            "info": video_info,
        }
    if source.has_reward:
        result["next.reward"] = {"dtype": "float32", "shape": [1], "names": None}
    scalar = {"timestamp": "float32"} | dict.fromkeys(INDEX_FEATURES[1:], "int64")
    result.update({key: {"dtype": dtype, "shape": [1], "names": None} for key, dtype in scalar.items()})
    return result


def frame_columns(episode: Episode, episode_index: int, start: int, fps: int) -> dict[str, np.ndarray]:
    """The data columns of one episode (``start``: the dataset index of its first frame)."""
    steps = np.arange(len(episode), dtype=np.int64)
    columns = {
        "observation.state": np.asarray(episode.qpos, np.float32),
        "action": np.asarray(episode.action, np.float32),
    }
    if episode.reward is not None:
        columns["next.reward"] = np.asarray(episode.reward, np.float32)
    columns["timestamp"] = (steps / fps).astype(np.float32)
    columns["frame_index"] = steps
    columns["episode_index"] = np.full(len(episode), episode_index, np.int64)
    columns["index"] = start + steps
    columns["task_index"] = np.zeros(len(episode), np.int64)
    return columns


def _arrow_table(columns: dict[str, np.ndarray]) -> pa.Table:
    arrays = {
        key: pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), values.shape[1])
        if values.ndim == 2
        else pa.array(values)
        for key, values in columns.items()
    }
    return pa.table(arrays)


def array_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """min, max, mean, std, count and quantiles over the first axis (one row per frame)."""
    rows = values.reshape(len(values), -1)
    stats = {
        "min": rows.min(axis=0),
        "max": rows.max(axis=0),
        "mean": rows.mean(axis=0, dtype=np.float64),
        "std": rows.std(axis=0, dtype=np.float64),
        "count": np.array([len(rows)]),
    }
    stats.update({key: np.quantile(rows, q, axis=0) for key, q in QUANTILES.items()})
    return stats


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats in [0, 1], shape (3, 1, 1), over evenly spaced frames (all of an episode
    under 100 frames, else ``max(100, T ** 0.75)``), frames of 300 px or more thinned to ~150 px;
    ``count`` is the number of frames used."""
    count = len(frames) if len(frames) < 100 else max(100, min(int(len(frames) ** 0.75), 10_000))
    picked = np.round(np.linspace(0, len(frames) - 1, count)).astype(int)
    longest = max(frames.shape[1:3])
    stride = longest // 150 if longest >= 300 else 1
    pixels = frames[picked, ::stride, ::stride].reshape(-1, 3) / 255.0
    stats = array_stats(pixels)
    stats = {key: value.reshape(3, 1, 1) for key, value in stats.items() if key != "count"}
    return stats | {"count": np.array([count])}


def aggregate_stats(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The stats of the union of episodes: exact min, max, mean and (population) std from the
    episodes' counts, means and stds; quantiles are the count-weighted mean of the episodes'."""
    counts = np.array([stats["count"][0] for stats in per_episode], dtype=np.float64)
    total = counts.sum()

    def weighted(values: np.ndarray) -> np.ndarray:
        return np.tensordot(counts, values, axes=1) / total

    means = np.stack([stats["mean"] for stats in per_episode])
    mean = weighted(means)
    variance = weighted(np.stack([stats["std"] ** 2 for stats in per_episode]) + (means - mean) ** 2)
    result = {
        "min": np.min([stats["min"] for stats in per_episode], axis=0),
        "max": np.max([stats["max"] for stats in per_episode], axis=0),
        "mean": mean,
        "std": np.sqrt(variance),
        "count": np.array([int(total)]),
    }
    result.update({key: weighted(np.stack([s[key] for s in per_episode])) for key in QUANTILES})
    return result


class FileSeries:
    """The numbered files of one stream (the data, or one camera's video): a new file, one chunk
    folder per ``CHUNKS_SIZE`` files, starts before an episode once the current one is full."""

    def __init__(self, root: Path, template: str, limit_mb: float, **names: str) -> None:
        self.root, self.template, self.limit_mb, self.names = root, template, limit_mb, names
        self.number = -1
        self.frames = 0
        """Frames in the current file so far."""

    @property
    def indices(self) -> tuple[int, int]:
        """(chunk_index, file_index) of the current file."""
        return divmod(self.number, CHUNKS_SIZE)

    @property
    def path(self) -> Path:
        chunk, file = self.indices
        return self.root / self.template.format(chunk_index=chunk, file_index=file, **self.names)

    def needs_new_file(self) -> bool:
        return self.number < 0 or self.path.stat().st_size >= self.limit_mb * 1e6

    def advance(self) -> Path:
        """Move on to the next file; its path, with the folders made."""
        self.number += 1
        self.frames = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        return self.path


class DataWriter:
    """The per-frame parquet files, one row group per episode."""

    def __init__(self, root: Path, limit_mb: float) -> None:
        self.files = FileSeries(root, DATA_PATH, limit_mb)
        self.writer: pq.ParquetWriter | None = None

    def write(self, table: pa.Table) -> dict[str, int]:
        """Append one episode; its ``data/chunk_index`` and ``data/file_index``."""
        if self.writer is None or self.files.needs_new_file():
            self.close()
            self.writer = pq.ParquetWriter(self.files.advance(), table.schema, compression="snappy")
        self.writer.write_table(table)
        chunk, file = self.files.indices
        return {"data/chunk_index": chunk, "data/file_index": file}

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class VideoWriter:
    """One camera's mp4 files: episodes encoded back to back, H.264 in yuv420p."""

    def __init__(self, root: Path, camera: str, size: tuple[int, int], fps: int, limit_mb: float) -> None:
        self.key = video_key(camera)
        self.files = FileSeries(root, VIDEO_PATH, limit_mb, video_key=self.key)
        self.size, self.fps = size, fps
        self.encoder: Any = None

    def _open(self) -> None:
        height, width = self.size
        self.encoder = imageio_ffmpeg.write_frames(
            str(self.files.advance()),
            (width, height),
            fps=self.fps,
            codec=VIDEO_CODEC,
            pix_fmt_out=PIXEL_FORMAT,
            quality=None,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-g", str(KEYFRAME_INTERVAL), "-crf", str(CRF)],
        )
        self.encoder.send(None)

    def write(self, frames: np.ndarray) -> dict[str, float | int]:
        """Append one episode's (T, H, W, 3) uint8 frames; where they lie in which file."""
        if self.encoder is None or self.files.needs_new_file():
            self.close()
            self._open()
        self.encoder.send(np.ascontiguousarray(frames, dtype=np.uint8))
        start = self.files.frames
        self.files.frames += len(frames)
        chunk, file = self.files.indices
        return {
            f"videos/{self.key}/chunk_index": chunk,
            f"videos/{self.key}/file_index": file,
            f"videos/{self.key}/from_timestamp": start / self.fps,
            f"videos/{self.key}/to_timestamp": self.files.frames / self.fps,
        }

    def close(self) -> None:
        if self.encoder is not None:
            self.encoder.close()
            self.encoder = None


def _stat_columns(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, list]:
    return {
        f"stats/{feature}/{name}": value.tolist()
        for feature, values in stats.items()
        for name, value in values.items()
    }


def _export_episode(
    source: Source, index: int, start: int, data: DataWriter, videos: list[VideoWriter]
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """Write one episode's frames and video segments; its episodes row and its stats."""
    path = source.files[index]
    episode = read_episode(path, cameras=())
    if (episode.reward is not None) != source.has_reward:
        raise EpisodeFormatError(
            f"{path}: /reward {'missing' if source.has_reward else 'present'}; expected as in "
            f"{source.files[0].name} (mixed folder?)"
        )
    columns = frame_columns(episode, index, start, source.fps)
    length = len(episode)
    row: dict[str, Any] = {"episode_index": index, "tasks": [TASK_SENTENCES[source.task]], "length": length}
    row |= data.write(_arrow_table(columns))
    row |= {"dataset_from_index": start, "dataset_to_index": start + length}
    stats = {key: array_stats(values) for key, values in columns.items()}
    for camera, video in zip(source.cameras, videos, strict=True):
        frames = read_episode(path, cameras=(camera,)).images[camera]
        row |= video.write(frames)
        stats[video.key] = image_stats(frames)
        del frames  # one camera's frames of one episode in memory at a time
    row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
    return row | _stat_columns(stats), stats


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """tasks.parquet as pandas writes a frame indexed by the task sentence (LeRobot reads it so)."""
    index = "__index_level_0__"
    pandas = {
        "index_columns": [index],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": index,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), index: pa.array(tasks)})
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas)}), path)


def _info(source: Source, episodes: int, frames: int, limits: tuple[float, float]) -> dict[str, Any]:
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": limits[0],
        "video_files_size_in_mb": limits[1],
        "fps": source.fps,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features(source),
    }


def _write_dataset(source: Source, root: Path, limits: tuple[float, float], bar: Iterable[int]) -> int:
    """Every file of the dataset under ``root``; the number of frames."""
    rows, per_episode, start = [], [], 0
    with ExitStack() as stack:
        data = DataWriter(root, limits[0])
        stack.callback(data.close)
        videos = [
            VideoWriter(root, camera, source.image_size, source.fps, limits[1]) for camera in source.cameras
        ]
        for video in videos:
            stack.callback(video.close)
        for index in bar:
            row, stats = _export_episode(source, index, start, data, videos)
            rows.append(row)
            per_episode.append(stats)
            start += row["length"]
    (root / EPISODES_PATH).parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), root / EPISODES_PATH)
    _write_tasks(root / "meta" / "tasks.parquet", [TASK_SENTENCES[source.task]])
    stats = {key: aggregate_stats([s[key] for s in per_episode]) for key in per_episode[0]}
    write_json(
        root / "meta" / "stats.json", {k: {n: v.tolist() for n, v in s.items()} for k, s in stats.items()}
    )
    write_json(root / "meta" / "info.json", _info(source, len(rows), start, limits))
    return start


def export_lerobot(
    data: str | os.PathLike,
    out: str | os.PathLike,
    *,
    data_file_size_mb: float = DATA_FILE_SIZE_MB,
    video_file_size_mb: float = VIDEO_FILE_SIZE_MB,
    show_progress: bool = True,
) -> ExportSummary:
    """Write the ALOHA recording ``data`` as a LeRobotDataset (v3.0) folder ``out``.

    Everything is written into a temporary sibling folder renamed to ``out`` at the end, so
    ``out`` never holds a half-written dataset; an existing non-empty ``out`` is refused.
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"{out}: already exists and is not empty; expected a new output folder")
    source = read_source(data)
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(temporary, ignore_errors=True)  # left by a killed run of this process id
    temporary.mkdir()
    bar = tqdm(range(len(source.files)), desc="export-lerobot", unit="episode", disable=not show_progress)
    try:
        frames = _write_dataset(source, temporary, (data_file_size_mb, video_file_size_mb), bar)
        if out.exists():
            out.rmdir()
        temporary.rename(out)
    finally:
        bar.close()
        shutil.rmtree(temporary, ignore_errors=True)
    return ExportSummary(out, len(source.files), frames, source.cameras)
