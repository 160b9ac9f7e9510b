"""Train on a LeRobotDataset v3.0 folder: ours from ``export-lerobot``, or LeRobot's ``aloha_sim_*``.

A folder is one when it holds ``meta/info.json``. The recording's :class:`EnvConfig` is inferred
from it (fps, the video features' cameras and size) and from the episodes' task sentence. Each
episode's state and action come from the data parquet files, its frames from its segment
(``from_timestamp`` .. ``to_timestamp`` at ``fps``) of each camera's mp4, each file decoded once,
in order. The frames are held in memory, resized; a set over the memory budget is refused.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import torch

from aloha_gpa.data.chunk.dataset import DemoDataset
from aloha_gpa.data.chunk.frames import DEFAULT_MEMORY_BUDGET, MemoryFrames, prepare_frames
from aloha_gpa.data.chunk.stats import normalization_stats_from_arrays
from aloha_gpa.data.folders import split_indices
from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.data.lerobot.format import CODEBASE_VERSION, TASK_SENTENCES, video_key
from aloha_gpa.envs import EnvConfig

INFO = "meta/info.json"
STATE, ACTION = "observation.state", "action"
JOINTS = 14
"""ALOHA's state and action size."""
RATES = (50, 100)
TASK_KEYWORDS = (("insertion", "insert"), ("transfer_cube", "cube"))
"""Sentences other than our export's: the task whose keyword (alone) the sentence holds."""


def is_lerobot_folder(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` is a LeRobotDataset (it holds ``meta/info.json``)."""
    return (Path(folder) / INFO).is_file()


@dataclass(frozen=True)
class LeRobotFolder:
    """A checked LeRobotDataset: info.json, the episodes' rows (by index) and the inferred env."""

    folder: Path
    info: dict[str, Any]
    episodes: list[dict[str, Any]]
    env: EnvConfig


def _load_info(path: Path) -> dict[str, Any]:
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise EpisodeFormatError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(info, dict) or info.get("codebase_version") != CODEBASE_VERSION:
        found = info.get("codebase_version") if isinstance(info, dict) else None
        raise EpisodeFormatError(
            f"{path}: codebase_version {found!r}; expected {CODEBASE_VERSION!r} (LeRobotDataset v3.0)"
        )
    if not isinstance(info.get("features"), dict):
        raise EpisodeFormatError(f"{path}: missing field 'features'; expected the dataset's features")
    return info


def _check_joints(path: Path, features: dict[str, Any]) -> None:
    for key in (STATE, ACTION):
        feature = features.get(key) or {}
        found = (feature.get("dtype"), feature.get("shape"))
        if found != ("float32", [JOINTS]):
            raise EpisodeFormatError(
                f"{path}: features.{key}: dtype {found[0]!r}, shape {found[1]!r}; "
                f"expected float32 of shape [{JOINTS}] (ALOHA's joints)"
            )


def _cameras(path: Path, features: dict[str, Any]) -> tuple[tuple[str, ...], tuple[int, int]]:
    """The video features' camera names and their (one) image size, from ``video.height|width``."""
    prefix = video_key("")
    videos = {
        k[len(prefix) :]: f for k, f in features.items() if k.startswith(prefix) and f.get("dtype") == "video"
    }
    if not videos:
        raise EpisodeFormatError(
            f"{path}: features: no video feature; expected {prefix}<camera> of dtype video"
        )
    sizes = {}
    for camera, feature in videos.items():
        info = feature.get("info") or {}
        size = (info.get("video.height"), info.get("video.width"))
        if not all(isinstance(side, int) and side > 0 for side in size):
            raise EpisodeFormatError(
                f"{path}: features.{prefix}{camera}.info: video.height/width {size}; "
                "expected positive integers"
            )
        sizes[camera] = size
    if len(set(sizes.values())) > 1:
        raise EpisodeFormatError(f"{path}: features: video sizes {sizes}; expected one size for every camera")
    return tuple(videos), next(iter(sizes.values()))


def task_of(sentence: str, path: Path) -> str:
    """The ALOHA task of a task sentence: our export's sentences, else by :data:`TASK_KEYWORDS`."""
    ours = {text: task for task, text in TASK_SENTENCES.items()}
    if sentence in ours:
        return ours[sentence]
    found = [task for task, keyword in TASK_KEYWORDS if keyword in sentence.lower()]
    if len(found) != 1:
        raise EpisodeFormatError(
            f"{path}: tasks: {sentence!r} names no one ALOHA task; expected an export-lerobot sentence "
            "or one with 'insert' (insertion) or 'cube' (transfer_cube)"
        )
    return found[0]


def _episode_rows(folder: Path) -> tuple[Path, list[dict[str, Any]]]:
    files = sorted((folder / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise EpisodeFormatError(f"{folder / 'meta' / 'episodes'}: no chunk-*/file-*.parquet; expected one")
    rows = [row for path in files for row in pq.read_table(path).to_pylist()]
    return files[0], sorted(rows, key=lambda row: row["episode_index"])


def read_lerobot_folder(folder: str | os.PathLike) -> LeRobotFolder:
    """Check a LeRobotDataset folder and infer its env; a one-line error naming file and field."""
    folder = Path(folder)
    path = folder / INFO
    info = _load_info(path)
    _check_joints(path, info["features"])
    cameras, image_size = _cameras(path, info["features"])
    fps = info.get("fps")
    if fps not in RATES:
        raise EpisodeFormatError(
            f"{path}: fps {fps!r}; expected one of {list(RATES)} (ALOHA's control rates)"
        )
    episodes_path, rows = _episode_rows(folder)
    tasks = {task_of(sentence, episodes_path) for row in rows for sentence in row.get("tasks") or []}
    if len(tasks) != 1:
        raise EpisodeFormatError(f"{episodes_path}: tasks: {sorted(tasks)}; expected one ALOHA task")
    try:
        env = EnvConfig(tasks.pop(), control_hz=fps, cameras=cameras, image_size=image_size)
    except ValueError as error:
        raise EpisodeFormatError(f"{path}: not an ALOHA environment ({error})") from None
    return LeRobotFolder(folder, info, rows, env)


def _joint_arrays(data: LeRobotFolder) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each episode's (state, action), (T, 14) float32, from the data files in frame order."""
    by_episode: dict[int, list[Any]] = defaultdict(list)
    files = sorted({(row["data/chunk_index"], row["data/file_index"]) for row in data.episodes})
    for chunk, file in files:
        path = data.folder / data.info["data_path"].format(chunk_index=chunk, file_index=file)
        table = pq.read_table(path, columns=[STATE, ACTION, "episode_index", "frame_index"])
        order = np.lexsort((table["frame_index"].to_numpy(), table["episode_index"].to_numpy()))
        table = table.take(order)
        state, action = (
            table[key].combine_chunks().flatten().to_numpy().reshape(-1, JOINTS) for key in (STATE, ACTION)
        )
        episode_index = table["episode_index"].to_numpy()
        for index in np.unique(episode_index):
            mask = episode_index == index
            by_episode[int(index)].append((state[mask], action[mask]))
    result = []
    for row in data.episodes:
        parts = by_episode.get(row["episode_index"], [])
        state = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, JOINTS), np.float32)
        if len(state) != row["length"]:
            raise EpisodeFormatError(
                f"{data.folder}: episode {row['episode_index']}: {len(state)} data rows; "
                f"expected its length {row['length']}"
            )
        result.append((state.astype(np.float32), np.concatenate([p[1] for p in parts]).astype(np.float32)))
    return result


def _decode_segments(
    path: Path, segments: list[tuple[int, int, int]], input_size: tuple[int, int]
) -> dict[int, torch.Tensor]:
    """Frames ``start .. stop-1`` of the video ``path`` for each (start, stop, length) segment,
    (T, 3, h, w) uint8 resized, by segment start; the file is decoded once, in order."""
    import imageio_ffmpeg  # its ffmpeg binary (~170 MB) is needed only where LeRobot videos are read

    stream = imageio_ffmpeg.read_frames(str(path))
    width, height = next(stream)["size"]
    result, frame_index = {}, 0
    try:
        for start, stop, length in sorted(segments):
            frames = []
            for raw in stream:
                if frame_index >= start:
                    frames.append(np.frombuffer(raw, np.uint8).reshape(height, width, 3))
                frame_index += 1
                if frame_index >= stop:
                    break
            if len(frames) != length or not frames:
                raise EpisodeFormatError(
                    f"{path}: {len(frames)} frames at {start}..{stop}; expected the episode's length {length}"
                )
            result[start] = prepare_frames(np.stack(frames), input_size)
    finally:
        stream.close()
    return result


def _camera_frames(
    data: LeRobotFolder, camera: str, positions: list[int], input_size: tuple[int, int]
) -> dict[int, torch.Tensor]:
    """Episodes ``positions``' frames of ``camera``, (T, 3, h, w) uint8 resized, by position."""
    key, fps = video_key(camera), data.info["fps"]
    by_file: dict[tuple[int, int], dict[int, tuple[int, int, int]]] = defaultdict(dict)
    for position in positions:
        row = data.episodes[position]
        start, stop = (round(row[f"videos/{key}/{end}_timestamp"] * fps) for end in ("from", "to"))
        file = (row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"])
        by_file[file][position] = (start, stop, row["length"])
    result = {}
    for (chunk, file), segments in sorted(by_file.items()):
        path = data.folder / data.info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
        if not path.is_file():
            raise EpisodeFormatError(f"{path}: video file not found; expected {key}'s frames")
        decoded = _decode_segments(path, list(segments.values()), input_size)
        result |= {position: decoded[segment[0]] for position, segment in segments.items()}
    return result


@dataclass
class LeRobotSets:
    """A LeRobotDataset's train and validation sets and the train set's normalisation stats."""

    train: DemoDataset
    val: DemoDataset
    stats: dict[str, np.ndarray]


def lerobot_demo_sets(
    folder: str | os.PathLike,
    *,
    chunk_size: int,
    cameras: tuple[str, ...],
    input_size: tuple[int, int] | None,
    val_fraction: float,
    seed: int,
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
) -> LeRobotSets:
    """The DemoDatasets of a LeRobotDataset, split by episode as ``split_episodes`` splits files."""
    data = read_lerobot_folder(folder)
    size = tuple(input_size) if input_size is not None else data.env.image_size
    frames_bytes = len(cameras) * 3 * size[0] * size[1] * sum(row["length"] for row in data.episodes)
    if frames_bytes > memory_budget:
        raise EpisodeFormatError(
            f"{data.folder}: its frames would take {frames_bytes / 1e9:.1f} GB in memory, over the "
            f"{memory_budget / 1e9:.1f} GB budget; LeRobotDataset folders are only trained on in memory"
        )
    joints = _joint_arrays(data)
    positions = list(range(len(data.episodes)))
    per_camera = [_camera_frames(data, camera, positions, size) for camera in cameras]
    frames = [torch.stack([camera[p] for camera in per_camera], dim=1) for p in positions]
    train, val = split_indices(len(positions), val_fraction=val_fraction, seed=seed)

    def dataset(chosen: list[int]) -> DemoDataset:
        store = MemoryFrames([frames[p] for p in chosen], cameras, str(data.folder))
        qpos, actions = [joints[p][0] for p in chosen], [joints[p][1] for p in chosen]
        return DemoDataset.from_arrays(store, qpos, actions, chunk_size=chunk_size)

    stats = normalization_stats_from_arrays([joints[p][0] for p in train], [joints[p][1] for p in train])
    return LeRobotSets(dataset(train), dataset(val), stats)
