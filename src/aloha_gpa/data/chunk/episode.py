"""Reading and writing one episode file, with validation that names the file and the field."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from aloha_gpa.data import folders
from aloha_gpa.data.chunk import schema
from aloha_gpa.data.hdf5 import EpisodeFormatError, format_error, open_hdf5, require_dataset


@dataclass
class EpisodeInfo:
    """Our metadata of an episode (absent from files written by ACT's recorder)."""

    task: str
    control_hz: int
    seed: int
    physics: str
    initial_env_state: np.ndarray
    success: bool
    strict_success: bool
    max_stage: int
    grasp_steps: dict[str, np.ndarray] = field(default_factory=dict)
    schema_version: int = schema.SCHEMA_VERSION


@dataclass
class Episode:
    """One demonstration: per-step arrays and, for files we wrote, their metadata."""

    qpos: np.ndarray
    qvel: np.ndarray
    action: np.ndarray
    images: dict[str, np.ndarray]
    reward: np.ndarray | None = None
    info: EpisodeInfo | None = None
    sim: bool = True

    def __len__(self) -> int:
        return len(self.action)


@dataclass(frozen=True)
class EpisodeSummary:
    """What a file holds, read without loading the arrays."""

    path: Path
    length: int
    cameras: tuple[str, ...]
    image_size: tuple[int, int] | None
    info: EpisodeInfo | None


DTYPE_CHECKS = {
    "float": (lambda dtype: dtype.kind == "f", "float32 or float64"),
    "uint8": (lambda dtype: dtype == np.uint8, "uint8"),
    "integer": (lambda dtype: dtype.kind in "iu", "an integer dtype"),
}


def _check(path: Path, item: h5py.Dataset, spec: schema.DatasetSpec, key: str, length: int | None) -> int:
    """Check one dataset's dtype, shape and length against ``spec``; returns its length."""
    accepts, dtype_name = DTYPE_CHECKS[spec.dtype]
    if not accepts(item.dtype):
        raise format_error(path, key, f"{dtype_name} values", str(item.dtype))
    fixed = spec.shape[1:]
    if len(item.shape) != len(spec.shape) or any(
        size is not None and size != actual for size, actual in zip(fixed, item.shape[1:], strict=True)
    ):
        wanted = ", ".join(["T", *("*" if size is None else str(size) for size in fixed)])
        raise format_error(path, key, f"shape ({wanted})", str(item.shape))
    if length is not None and item.shape[0] != length:
        raise format_error(
            path, key, f"episode length {length} (as {schema.ACTION})", f"length {item.shape[0]}"
        )
    return item.shape[0]


def _validate(file: h5py.File, path: Path) -> tuple[int, tuple[str, ...], tuple[int, int] | None]:
    """Check every dataset's presence, dtype, shape and length; returns (T, cameras, (H, W))."""
    spec = schema.ACTION_SPEC
    length = _check(path, require_dataset(file, path, spec.key), spec, spec.key, None)
    for spec in schema.STEP_SPECS:
        if spec.required or spec.key in file:
            _check(path, require_dataset(file, path, spec.key), spec, spec.key, length)
    if schema.IMAGES not in file:
        raise format_error(path, schema.IMAGES, "a group of camera images", "nothing (missing key)")
    cameras = tuple(file[schema.IMAGES])
    size = None
    for camera in cameras:
        key = f"{schema.IMAGES}/{camera}"
        item = require_dataset(file, path, key)
        _check(path, item, schema.IMAGE_SPEC, key, length)
        if size is not None and item.shape[1:3] != size:
            raise format_error(path, key, f"image size {size} (as the other cameras)", str(item.shape[1:3]))
        size = item.shape[1:3]
    return length, cameras, size


def _read_info(file: h5py.File, path: Path) -> EpisodeInfo | None:
    attrs = file.attrs
    present = [key for key in schema.OUR_ATTRS if key in attrs]
    if not present:
        return None
    missing = [key for key in schema.OUR_ATTRS if key not in attrs]
    if missing:
        raise format_error(path, f"attrs[{missing[0]!r}]", "our metadata attribute", "nothing (missing key)")
    version = int(attrs[schema.ATTR_SCHEMA_VERSION])
    if version > schema.SCHEMA_VERSION:
        raise format_error(path, "attrs['schema_version']", f"<= {schema.SCHEMA_VERSION}", str(version))
    return EpisodeInfo(
        task=str(attrs[schema.ATTR_TASK]),
        control_hz=int(attrs[schema.ATTR_CONTROL_HZ]),
        seed=int(attrs[schema.ATTR_SEED]),
        physics=str(attrs[schema.ATTR_PHYSICS]),
        initial_env_state=np.asarray(attrs[schema.ATTR_INITIAL_ENV_STATE], dtype=np.float64),
        success=bool(attrs[schema.ATTR_SUCCESS]),
        strict_success=bool(attrs[schema.ATTR_STRICT_SUCCESS]),
        max_stage=int(attrs[schema.ATTR_MAX_STAGE]),
        grasp_steps={
            arm: np.asarray(attrs[key], dtype=np.int64) for arm, key in schema.ATTR_GRASP_STEPS.items()
        },
        schema_version=version,
    )


def summarize_episode(path: str | os.PathLike) -> EpisodeSummary:
    """Validate a file's layout and read its metadata, without loading the arrays."""
    path = Path(path)
    with open_hdf5(path) as file:
        length, cameras, size = _validate(file, path)
        return EpisodeSummary(path, length, cameras, size, _read_info(file, path))


def read_episode(path: str | os.PathLike, *, cameras: tuple[str, ...] | None = None) -> Episode:
    """Read and validate an episode file.

    Args:
        path: the ``.hdf5`` file (ours or ACT's).
        cameras: which cameras' images to load; ``None`` loads all, ``()`` none.
    """
    path = Path(path)
    with open_hdf5(path) as file:
        _, available, _ = _validate(file, path)
        wanted = available if cameras is None else tuple(cameras)
        for camera in wanted:
            if camera not in available:
                raise format_error(
                    path, f"{schema.IMAGES}/{camera}", "a camera in the file", f"only {list(available)}"
                )
        try:
            return Episode(
                qpos=file[schema.QPOS][()],
                qvel=file[schema.QVEL][()],
                action=file[schema.ACTION][()],
                images={camera: file[f"{schema.IMAGES}/{camera}"][()] for camera in wanted},
                reward=file[schema.REWARD][()] if schema.REWARD in file else None,
                info=_read_info(file, path),
                sim=bool(file.attrs.get(schema.ATTR_SIM, True)),
            )
        except OSError as error:
            raise EpisodeFormatError(f"{path}: data unreadable (truncated or corrupt: {error})") from None


class EpisodeWriter:
    """Writes one episode file while it is recorded, so camera frames go to disk as they come.

    Every dataset is created up front (``steps`` long, in the layout ``write_episode`` always
    wrote), frames are written one step at a time (:meth:`write_frames`), and :meth:`finish`
    adds the per-step arrays and the metadata. The file is a temporary one renamed into place by
    ``finish``; leaving the ``with`` block by an exception removes it, so no half-written episode
    is ever left behind. Peak memory no longer grows with the episode's length or camera count.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        steps: int,
        state_size: int,
        action_size: int,
        cameras: tuple[str, ...],
        image_size: tuple[int, int],
        compression: str = "lzf",
        sim: bool = True,
    ) -> None:
        if compression not in folders.COMPRESSIONS:
            raise ValueError(f"compression: {compression!r}; allowed: {list(folders.COMPRESSIONS)}")
        self.path = Path(path)
        self._temporary = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}")
        self._file = h5py.File(self._temporary, "w", track_order=True)
        kwargs = {"track_times": False}
        file = self._file
        file.attrs[schema.ATTR_SIM] = sim
        file.create_dataset(schema.QPOS, (steps, state_size), np.float32, **kwargs)
        file.create_dataset(schema.QVEL, (steps, state_size), np.float32, **kwargs)
        file.create_group(schema.IMAGES, track_order=True)  # cameras keep their order
        filter_ = None if compression == "none" else compression
        self.images = {
            camera: file.create_dataset(
                f"{schema.IMAGES}/{camera}",
                (steps, *image_size, 3),
                np.uint8,
                chunks=(1, *image_size, 3),
                compression=filter_,
                **kwargs,
            )
            for camera in cameras
        }
        file.create_dataset(schema.ACTION, (steps, action_size), np.float32, **kwargs)

    def write_frames(self, step: int, frames: dict[str, np.ndarray]) -> None:
        """Every camera's frame (H, W, 3) uint8 of ``step``."""
        for camera, dataset in self.images.items():
            dataset[step] = frames[camera]

    def finish(
        self,
        *,
        qpos: np.ndarray,
        qvel: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray | None = None,
        info: EpisodeInfo | None = None,
    ) -> Path:
        """The per-step arrays and metadata; closes the file and renames it into place."""
        file = self._file
        file[schema.QPOS][...] = np.asarray(qpos, np.float32)
        file[schema.QVEL][...] = np.asarray(qvel, np.float32)
        file[schema.ACTION][...] = np.asarray(action, np.float32)
        if reward is not None:
            file.create_dataset(schema.REWARD, data=np.asarray(reward, np.uint8), track_times=False)
        if info is not None:
            _write_info(file, info)
        file.close()
        os.replace(self._temporary, self.path)
        return self.path

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *exc) -> None:
        if self._file.id.valid:
            self._file.close()
        self._temporary.unlink(missing_ok=True)


def write_episode(path: str | os.PathLike, episode: Episode, *, compression: str = "lzf") -> Path:
    """Write ``episode`` atomically (temporary file, then rename); returns the final path."""
    images = {camera: np.asarray(frames, dtype=np.uint8) for camera, frames in episode.images.items()}
    shape = next(iter(images.values())).shape[1:3] if images else (0, 0)
    steps, state_size = np.shape(episode.qpos)
    with EpisodeWriter(
        path,
        steps=steps,
        state_size=state_size,
        action_size=np.shape(episode.action)[1],
        cameras=tuple(images),
        image_size=shape,
        compression=compression,
        sim=episode.sim,
    ) as writer:
        for camera, frames in images.items():
            writer.images[camera][...] = frames
        return writer.finish(
            qpos=episode.qpos,
            qvel=episode.qvel,
            action=episode.action,
            reward=episode.reward,
            info=episode.info,
        )


def _write_info(file: h5py.File, info: EpisodeInfo) -> None:
    attrs = file.attrs
    attrs[schema.ATTR_SCHEMA_VERSION] = info.schema_version
    attrs[schema.ATTR_TASK] = info.task
    attrs[schema.ATTR_CONTROL_HZ] = info.control_hz
    attrs[schema.ATTR_SEED] = info.seed
    attrs[schema.ATTR_PHYSICS] = info.physics
    attrs[schema.ATTR_INITIAL_ENV_STATE] = np.asarray(info.initial_env_state, np.float64)
    attrs[schema.ATTR_SUCCESS] = info.success
    attrs[schema.ATTR_STRICT_SUCCESS] = info.strict_success
    attrs[schema.ATTR_MAX_STAGE] = info.max_stage
    for arm, key in schema.ATTR_GRASP_STEPS.items():
        attrs[key] = np.asarray(info.grasp_steps.get(arm, []), dtype=np.int64)
