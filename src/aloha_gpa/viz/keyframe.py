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

Keyframe-policy rollouts (:class:`KeyframeRolloutLogger`, ``aloha-gpa eval --rerun``), under
``{task}_{index}/`` on the ``keyframe`` timeline (one step per predicted keyframe):

- ``world/cloud``: the fused, subsampled cloud the policy saw; ``world/predicted``: the predicted
  keyframe (position and gripper axes), ``world/zoom_centre``: the coarse stage's point;
  ``world/demo``: the scripted demo's keyframe of this step (the seed's demonstration; the
  "true" keyframe while the rollout follows the demo);
- ``views/{coarse,fine}/{view}``: the rendered virtual views (RGB channels);
  ``heatmaps/{coarse,fine}/{view}``: the predicted heatmaps (softmax per view), and
  ``labels/{coarse,fine}/{view}``: the soft labels of the demo's keyframe in the same views;
- ``success``, ``failure``: the step's outcome.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr
import torch

from aloha_gpa.data.keyframe.episode import KeyframeEpisode, read_keyframe_episode
from aloha_gpa.envs.panda.constants import CONTROL_HZ
from aloha_gpa.geometry import SCENE_BOUNDS
from aloha_gpa.models.keyframe.policy import KeyframePolicy, KeyframePrediction
from aloha_gpa.models.keyframe.render import VIEWS
from aloha_gpa.viz.recording import RecordingFile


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
    with RecordingFile(out_path) as logger:
        log_keyframe_episode(logger.recording, episode, Path(episode_path).stem)
    return Path(out_path)


def view_keyframe_episode(episode_path: str | os.PathLike) -> None:
    """Show the keyframe episode ``episode_path`` in a newly spawned rerun viewer."""
    episode = read_keyframe_episode(episode_path)
    with RecordingFile(None) as logger:
        log_keyframe_episode(logger.recording, episode, Path(episode_path).stem)


def _heat_image(logits: torch.Tensor) -> np.ndarray:
    """A (R, R) heatmap's softmax scaled to [0, 255] uint8 (its maximum white)."""
    probabilities = logits.flatten().softmax(-1).view_as(logits)
    return (255 * probabilities / probabilities.max().clamp_min(1e-12)).byte().cpu().numpy()


def _label_image(label: torch.Tensor) -> np.ndarray:
    return (255 * label / label.max().clamp_min(1e-12)).byte().cpu().numpy()


def _rgb_image(view: torch.Tensor) -> np.ndarray:
    """The RGB channels (3..5) of a rendered (10, R, R) view as (R, R, 3) uint8."""
    return (255 * view[3:6].clamp(0, 1)).permute(1, 2, 0).byte().cpu().numpy()


class KeyframeRolloutLogger:
    """Writes keyframe-policy rollouts to one .rrd file (the module docstring's layout).

    The demo keyframes come from the task's script run with the episode's seed and variation.
    """

    def __init__(self, path: str | os.PathLike | None, policy: KeyframePolicy) -> None:
        self._logger = RecordingFile(path)
        self._policy = policy
        self._name = ""
        self._demo: np.ndarray = np.zeros((0, 9))

    def __enter__(self) -> KeyframeRolloutLogger:
        return self

    def __exit__(self, kind, error, traceback) -> None:
        self._logger.__exit__(kind, error, traceback)

    @property
    def recording(self) -> rr.RecordingStream:
        return self._logger.recording

    def begin_episode(self, name: str, *, task: str, seed: int, variation: int, description: str) -> None:
        from aloha_gpa import envs
        from aloha_gpa.envs.panda.scripted import run_script

        self._name = name
        script = run_script(envs.load(task, cameras=()), seed, variation=variation)
        self._demo = np.asarray(script.keyframe_actions) if script.success else np.zeros((0, 9))
        self.recording.log(
            f"{name}/info",
            rr.TextDocument(
                f"**{name}**: {task}, seed {seed}, variation {variation}: *{description}*; "
                f"the scripted demo has {len(self._demo)} keyframes",
                media_type="text/markdown",
            ),
            static=True,
        )

    def _log_views(self, prediction: KeyframePrediction, step: int) -> None:
        name, labels = self._name, None
        if step < len(self._demo):
            position = torch.as_tensor(self._demo[None, step, :3], device=prediction.position.device)
            labels = self._policy.label_heatmaps(position, prediction.zoom_centre)
        stages = {
            "coarse": (prediction.coarse_views, prediction.coarse_heatmaps),
            "fine": (prediction.fine_views, prediction.fine_heatmaps),
        }
        for index, (stage, (views, heatmaps)) in enumerate(stages.items()):
            for v, view in enumerate(VIEWS):
                self.recording.log(f"{name}/views/{stage}/{view.name}", rr.Image(_rgb_image(views[0, v])))
                self.recording.log(
                    f"{name}/heatmaps/{stage}/{view.name}", rr.Image(_heat_image(heatmaps[0, v]))
                )
                if labels is not None:
                    self.recording.log(
                        f"{name}/labels/{stage}/{view.name}", rr.Image(_label_image(labels[index][0, v]))
                    )

    def log_step(self, step: int, batch: dict, prediction: KeyframePrediction, info: dict) -> None:
        name, recording = self._name, self.recording
        recording.set_time("keyframe", sequence=step)
        mask = batch["mask"][0]
        points = batch["points"][0][mask].cpu().numpy()
        colors = (255 * batch["colors"][0][mask]).byte().cpu().numpy()
        recording.log(f"{name}/world/cloud", rr.Points3D(points, colors=colors, radii=0.003))
        action = prediction.actions()[0]
        state = f"{'open' if action[7] > 0.5 else 'closed'}{' ignore' if action[8] > 0.5 else ''}"
        recording.log(
            f"{name}/world/predicted",
            rr.Transform3D(translation=action[:3], quaternion=rr.Quaternion(xyzw=[*action[4:7], action[3]])),
            rr.TransformAxes3D(0.08),
        )
        recording.log(
            f"{name}/world/predicted/label",
            rr.Points3D([[0, 0, 0]], labels=[f"k{step} {state}"], radii=0.008),
        )
        recording.log(
            f"{name}/world/zoom_centre",
            rr.Points3D(prediction.zoom_centre[0].cpu().numpy()[None], radii=0.006, colors=[0, 160, 255]),
        )
        if step < len(self._demo):
            recording.log(
                f"{name}/world/demo",
                rr.Points3D(self._demo[None, step, :3], radii=0.008, colors=[255, 200, 0]),
            )
        self._log_views(prediction, step)
        recording.log(f"{name}/success", rr.Scalars(float(info["is_success"])))
        if info["failure"]:
            recording.log(f"{name}/failure", rr.TextLog(info["failure"]))
