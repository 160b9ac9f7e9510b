"""Keyframe episodes of the Panda suite: one HDF5 file per scripted demonstration.

Layout (``format`` attribute ``"aloha_gpa/keyframe-episode"``):

- attributes: ``task``, ``variation``, ``seed``, ``success``, ``descriptions`` (JSON list),
  ``control_hz``, ``env`` (the recording's :class:`~aloha_gpa.envs.EnvConfig` as JSON: cameras,
  size, look; its ``seed`` and ``variation`` are ``null``, the episode's own are the attributes
  above; files written before hold them there too), ``schema_version``;
- ``low_dim/``: the full 20 Hz trajectory, one row per frame: ``joint_positions`` (T, 7),
  ``joint_velocities`` (T, 7), ``tcp_pose`` (T, 7; xyz + wxyz), ``gripper_open`` (T,),
  ``finger_positions`` (T, 2), ``low_dim_state`` (T, 4);
- ``keyframes/``: ``steps`` (K,) and ``actions`` (K, 9): RVT's ``[x, y, z, qw, qx, qy, qz,
  gripper_open, ignore_collisions]``, the flag taken from the path *into* each keyframe;
- ``frames/``: ``steps`` (F,), the frames with images (every keyframe, the first frame and every
  10th by default), and per camera ``rgb/<camera>`` (F, H, W, 3) uint8, ``depth/<camera>`` (F, H, W)
  float32 metres, ``extrinsics/<camera>`` (F, 4, 4) camera-to-world, ``intrinsics/<camera>`` (3, 3).

Point clouds are not stored: :meth:`KeyframeEpisode.frame` rebuilds them from depth and the
camera matrices. Files are written to a temporary name and renamed, never left half-written.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import h5py
import numpy as np

from aloha_gpa.data.hdf5 import EpisodeFormatError, format_error, open_hdf5, require_dataset

FORMAT = "aloha_gpa/keyframe-episode"
SCHEMA_VERSION = 1
LOW_DIM = {
    "joint_positions": (7,),
    "joint_velocities": (7,),
    "tcp_pose": (7,),
    "gripper_open": (),
    "finger_positions": (2,),
    "low_dim_state": (4,),
}
"""Per-frame trajectory arrays and their per-frame shapes."""
ATTRS = ("task", "variation", "seed", "success", "descriptions", "control_hz", "env", "schema_version")


class CameraGeometry(NamedTuple):
    """An episode's camera matrices: ``intrinsics`` (3, 3) and ``extrinsics`` (F, 4, 4) per
    camera, and the ``far`` clip distance its depths were rendered with."""

    far: float
    intrinsics: dict[str, np.ndarray]
    extrinsics: dict[str, np.ndarray]


@dataclass
class KeyframeEpisode:
    """One recorded keyframe demonstration (the arrays are loaded; images on demand by :meth:`frame`)."""

    path: Path
    task: str
    variation: int
    seed: int
    success: bool
    descriptions: tuple[str, ...]
    env: dict[str, Any]
    keyframe_steps: np.ndarray
    keyframe_actions: np.ndarray
    low_dim: dict[str, np.ndarray]
    image_steps: np.ndarray
    cameras: tuple[str, ...]
    _geometry: CameraGeometry | None = field(default=None, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.low_dim["gripper_open"])

    @property
    def joint_velocities(self) -> np.ndarray:
        return self.low_dim["joint_velocities"]

    @property
    def joint_positions(self) -> np.ndarray:
        return self.low_dim["joint_positions"]

    @property
    def gripper_open(self) -> np.ndarray:
        return self.low_dim["gripper_open"]

    @property
    def tcp_pose(self) -> np.ndarray:
        return self.low_dim["tcp_pose"]

    def frame(self, step: int) -> dict[str, Any]:
        """The observation at ``step`` (one of :attr:`image_steps`): low-dim entries, and per camera
        ``rgb``, ``depth``, ``point_cloud``, ``intrinsics``, ``extrinsics``."""
        from aloha_gpa.envs.panda.cameras import depth_to_points  # light: numpy and mujoco only

        matches = np.flatnonzero(self.image_steps == step)
        if not len(matches):
            raise ValueError(
                f"step: {step} has no images in {self.path}; frames with images: {self.image_steps}"
            )
        row = int(matches[0])
        observation: dict[str, Any] = {key: values[step] for key, values in self.low_dim.items()}
        observation["gripper_open"] = np.atleast_1d(observation["gripper_open"])  # (1,) as in the env
        geometry = self.geometry()
        fields: dict[str, dict[str, np.ndarray]] = {
            "rgb": {},
            "depth": {},
            "point_cloud": {},
            "intrinsics": {},
            "extrinsics": {},
        }
        with open_hdf5(self.path) as file:
            for camera in self.cameras:
                depth = file[f"frames/depth/{camera}"][row]
                intrinsic, extrinsic = geometry.intrinsics[camera], geometry.extrinsics[camera][row]
                fields["rgb"][camera] = file[f"frames/rgb/{camera}"][row]
                fields["depth"][camera] = depth
                fields["intrinsics"][camera] = intrinsic.copy()
                fields["extrinsics"][camera] = extrinsic.copy()
                fields["point_cloud"][camera] = depth_to_points(depth, intrinsic, extrinsic, geometry.far)
        observation.update(fields)
        return observation

    def geometry(self) -> CameraGeometry:
        """The cameras' matrices and far plane, read from the file once and then kept: a training
        item reads one frame, and these 2 x cameras small reads cost about as much as its images."""
        if self._geometry is None:
            with open_hdf5(self.path) as file:
                self._geometry = CameraGeometry(
                    far=float(file["frames"].attrs["far"]),
                    intrinsics={c: file[f"frames/intrinsics/{c}"][()] for c in self.cameras},
                    extrinsics={c: file[f"frames/extrinsics/{c}"][()] for c in self.cameras},
                )
        return self._geometry


def write_keyframe_episode(
    path: Path,
    attrs: dict[str, Any],
    low_dim: dict[str, np.ndarray],
    keyframe_steps: np.ndarray,
    keyframe_actions: np.ndarray,
    frames: dict[str, Any],
    compression: str | None = "lzf",
) -> Path:
    """Write one episode atomically (``path.tmp-<pid>`` then rename); returns ``path``.

    ``frames``: ``steps`` (F,), ``far`` (float), and ``rgb`` / ``depth`` / ``extrinsics`` /
    ``intrinsics`` dicts by camera.
    """
    path = Path(path)
    temporary = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(temporary, "w") as file:
            file.attrs["format"] = FORMAT
            file.attrs["schema_version"] = SCHEMA_VERSION
            for key, value in attrs.items():
                file.attrs[key] = json.dumps(value) if isinstance(value, list | tuple | dict) else value
            for key, values in low_dim.items():
                file.create_dataset(f"low_dim/{key}", data=np.asarray(values, dtype=np.float64))
            file.create_dataset("keyframes/steps", data=np.asarray(keyframe_steps, dtype=np.int64))
            file.create_dataset("keyframes/actions", data=np.asarray(keyframe_actions, dtype=np.float64))
            group = file.create_group("frames")
            group.attrs["far"] = frames["far"]
            group.create_dataset("steps", data=np.asarray(frames["steps"], dtype=np.int64))
            for camera, images in frames["rgb"].items():
                depth = frames["depth"][camera]
                group.create_dataset(
                    f"rgb/{camera}", data=images, compression=compression, chunks=_per_frame(images)
                )
                group.create_dataset(
                    f"depth/{camera}", data=depth, compression=compression, chunks=_per_frame(depth)
                )
                group.create_dataset(f"extrinsics/{camera}", data=frames["extrinsics"][camera])
                group.create_dataset(f"intrinsics/{camera}", data=frames["intrinsics"][camera])
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


def _per_frame(images: np.ndarray) -> tuple[int, ...] | bool:
    """One frame per HDF5 chunk: a training item reads one frame, and h5py's automatic chunks
    (5 frames x 32 x 32 here) made each read decompress five frames in 16 pieces (38 -> 8 ms a
    frame of four cameras, measured); automatic chunks for an empty stack."""
    images = np.asarray(images)
    return (1, *images.shape[1:]) if len(images) else True


def is_keyframe_file(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file in this format (no validation beyond the tag)."""
    try:
        with h5py.File(path, "r") as file:
            return file.attrs.get("format") == FORMAT
    except OSError:
        return False


def _attributes(file: h5py.File, path: Path) -> dict[str, Any]:
    if file.attrs.get("format") != FORMAT:
        raise format_error(path, "attrs['format']", repr(FORMAT), repr(file.attrs.get("format")))
    missing = [key for key in ATTRS if key not in file.attrs]
    if missing:
        raise format_error(
            path, f"attrs[{missing[0]!r}]", "a keyframe-episode attribute", "nothing (missing key)"
        )
    if int(file.attrs["schema_version"]) > SCHEMA_VERSION:
        raise format_error(
            path, "attrs['schema_version']", f"<= {SCHEMA_VERSION}", str(file.attrs["schema_version"])
        )
    values = {key: file.attrs[key] for key in ATTRS}
    for key in ("descriptions", "env"):
        try:
            values[key] = json.loads(values[key])
        except (TypeError, json.JSONDecodeError):
            raise format_error(path, f"attrs[{key!r}]", "JSON", repr(values[key])[:40]) from None
    return values


def _low_dim(file: h5py.File, path: Path) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    length = None
    for key, shape in LOW_DIM.items():
        item = require_dataset(file, path, f"low_dim/{key}")
        if item.shape[1:] != shape or item.dtype.kind != "f":
            raise format_error(
                path, f"low_dim/{key}", f"float (T, {', '.join(map(str, shape))})", str(item.shape)
            )
        if length is not None and item.shape[0] != length:
            raise format_error(path, f"low_dim/{key}", f"length {length}", str(item.shape[0]))
        length = item.shape[0]
        arrays[key] = item[()]
    return arrays


def _keyframes(file: h5py.File, path: Path, length: int) -> tuple[np.ndarray, np.ndarray]:
    steps = require_dataset(file, path, "keyframes/steps")[()]
    actions = require_dataset(file, path, "keyframes/actions")[()]
    if actions.ndim != 2 or actions.shape[1] != 9 or len(actions) != len(steps):
        raise format_error(path, "keyframes/actions", f"shape ({len(steps)}, 9)", str(actions.shape))
    if len(steps) and (steps.min() < 0 or steps.max() >= length or np.any(np.diff(steps) <= 0)):
        raise format_error(
            path, "keyframes/steps", f"increasing frames in [0, {length})", str(steps.tolist())
        )
    return steps.astype(np.int64), actions


def _cameras(file: h5py.File, path: Path, frames: int) -> tuple[str, ...]:
    if "frames/rgb" not in file:
        raise format_error(path, "frames/rgb", "a group of camera images", "nothing (missing key)")
    cameras = tuple(file["frames/rgb"])
    for camera in cameras:
        for kind in ("rgb", "depth", "extrinsics"):
            item = require_dataset(file, path, f"frames/{kind}/{camera}")
            if item.shape[0] != frames:
                raise format_error(path, f"frames/{kind}/{camera}", f"{frames} frames", str(item.shape[0]))
        require_dataset(file, path, f"frames/intrinsics/{camera}")
    return cameras


def read_keyframe_episode(path: str | os.PathLike) -> KeyframeEpisode:
    """Read and validate a keyframe episode; a malformed file raises ``EpisodeFormatError``
    naming the file and the field."""
    path = Path(path)
    with open_hdf5(path) as file:
        attrs = _attributes(file, path)
        low_dim = _low_dim(file, path)
        length = len(low_dim["gripper_open"])
        steps, actions = _keyframes(file, path, length)
        image_steps = require_dataset(file, path, "frames/steps")[()].astype(np.int64)
        if len(image_steps) and (
            image_steps.min() < 0 or image_steps.max() >= length or np.any(np.diff(image_steps) <= 0)
        ):
            raise format_error(
                path, "frames/steps", f"increasing frames in [0, {length})", str(image_steps.tolist())
            )
        cameras = _cameras(file, path, len(image_steps))
    return KeyframeEpisode(
        path=path,
        task=str(attrs["task"]),
        variation=int(attrs["variation"]),
        seed=int(attrs["seed"]),
        success=bool(attrs["success"]),
        descriptions=tuple(attrs["descriptions"]),
        env=attrs["env"],
        keyframe_steps=steps,
        keyframe_actions=actions,
        low_dim=low_dim,
        image_steps=image_steps,
        cameras=cameras,
    )


__all__ = [
    "EpisodeFormatError",
    "KeyframeEpisode",
    "is_keyframe_file",
    "read_keyframe_episode",
    "write_keyframe_episode",
]
