"""Rerun recordings of Panda keyframe episodes: the fused point cloud, camera frusta, TCP path.

Layout, under ``{name}/`` on the ``step`` and ``time`` timelines (20 Hz):

- ``world/cloud``: the four cameras' points fused (inside the workspace cube, with their colours)
  at every frame that has images;
- ``world/cameras/{camera}``: each camera's pose and pinhole (a frustum in the 3-D view) with its
  RGB image;
- ``world/tcp_path`` (static): the TCP's path; ``world/keyframes`` (static): each keyframe's
  target position, labelled with its index, gripper state and collision flag; ``world/tcp``:
  the TCP at every frame;
- ``gripper_open`` and ``joint_speed`` (the fastest joint, rad/s): scalar series, the signals
  PerAct's keyframe heuristic reads.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr

from aloha_gpa.data.keyframe_episode import KeyframeEpisode, read_keyframe_episode
from aloha_gpa.envs.panda.constants import CONTROL_HZ, SCENE_BOUNDS
from aloha_gpa.viz import RolloutLogger


def fused_cloud(frame: dict) -> tuple[np.ndarray, np.ndarray]:
    """All cameras' points inside the workspace cube (N, 3) and their colours (N, 3) uint8."""
    points = np.concatenate([cloud.reshape(-1, 3) for cloud in frame["point_cloud"].values()])
    colors = np.concatenate([image.reshape(-1, 3) for image in frame["rgb"].values()])
    low, high = np.array(SCENE_BOUNDS[:3]), np.array(SCENE_BOUNDS[3:])
    keep = np.all((points >= low) & (points <= high), axis=1)  # NaN compares false: dropped
    return points[keep], colors[keep]


def _log_static(recording: rr.RecordingStream, episode: KeyframeEpisode, name: str) -> None:
    recording.log(
        f"{name}/info",
        rr.TextDocument(
            f"**{name}**: {episode.task}, variation {episode.variation}, seed {episode.seed}: "
            f"*{episode.descriptions[0]}*; success {episode.success}",
            media_type="text/markdown",
        ),
        static=True,
    )
    recording.log(f"{name}/world/tcp_path", rr.LineStrips3D([episode.tcp_pose[:, :3]]), static=True)
    labels = [
        f"k{i} {'open' if a[7] > 0.5 else 'closed'}{' ignore' if a[8] > 0.5 else ''}"
        for i, a in enumerate(episode.keyframe_actions)
    ]
    recording.log(
        f"{name}/world/keyframes",
        rr.Points3D(episode.keyframe_actions[:, :3], labels=labels, radii=0.008, colors=[255, 200, 0]),
        static=True,
    )


def _log_frame(recording: rr.RecordingStream, episode: KeyframeEpisode, name: str, step: int) -> None:
    frame = episode.frame(step)
    points, colors = fused_cloud(frame)
    recording.log(f"{name}/world/cloud", rr.Points3D(points, colors=colors, radii=0.003))
    for camera in episode.cameras:
        extrinsic, intrinsic = frame["extrinsics"][camera], frame["intrinsics"][camera]
        height, width = frame["rgb"][camera].shape[:2]
        entity = f"{name}/world/cameras/{camera}"
        recording.log(entity, rr.Transform3D(translation=extrinsic[:3, 3], mat3x3=extrinsic[:3, :3]))
        recording.log(
            entity,
            rr.Pinhole(
                image_from_camera=intrinsic, resolution=[width, height], camera_xyz=rr.ViewCoordinates.RDF
            ),
        )
        recording.log(f"{entity}/rgb", rr.Image(frame["rgb"][camera]))


def log_keyframe_episode(recording: rr.RecordingStream, episode: KeyframeEpisode, name: str) -> None:
    """Log one keyframe episode into ``recording`` under ``{name}/``."""
    _log_static(recording, episode, name)
    with_images = set(episode.image_steps.tolist())
    speeds = np.abs(episode.joint_velocities).max(axis=1)
    for step in range(len(episode)):
        recording.set_time("step", sequence=step)
        recording.set_time("time", duration=step / CONTROL_HZ)
        recording.log(f"{name}/world/tcp", rr.Points3D(episode.tcp_pose[step, :3], radii=0.006))
        recording.log(f"{name}/gripper_open", rr.Scalars(float(episode.gripper_open[step])))
        recording.log(f"{name}/joint_speed", rr.Scalars(float(speeds[step])))
        if step in with_images:
            _log_frame(recording, episode, name, step)


def save_keyframe_recording(episode_path: str | os.PathLike, out_path: str | os.PathLike) -> Path:
    """Write the keyframe episode ``episode_path`` to the rerun file ``out_path`` (atomically)."""
    episode = read_keyframe_episode(episode_path)
    with RolloutLogger(out_path) as logger:
        log_keyframe_episode(logger.recording, episode, Path(episode_path).stem)
    return Path(out_path)


def view_keyframe_episode(episode_path: str | os.PathLike) -> None:
    """Show the keyframe episode ``episode_path`` in a newly spawned rerun viewer."""
    episode = read_keyframe_episode(episode_path)
    with RolloutLogger(None) as logger:
        log_keyframe_episode(logger.recording, episode, Path(episode_path).stem)
