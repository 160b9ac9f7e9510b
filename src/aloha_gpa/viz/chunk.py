"""Rerun recordings of demonstrations and policy rollouts.

Each episode lives under its own entity prefix ``{name}/`` on two timelines, ``time`` (seconds,
``step / control_hz``) and ``step``:

- ``{name}/cameras/{camera}``: the camera images (JPEG unless ``jpeg_quality=None``);
- ``{name}/qpos/{joint}``, ``{name}/action/{joint}``: one scalar series per joint of
  :data:`~aloha_gpa.envs.aloha.constants.JOINT_NAMES`;
- ``{name}/reward/stage``, ``{name}/reward/success``: the reward stage and success (0 or 1);
- ``{name}/chunk``: the predicted action chunk as one labelled 2D line strip per joint, x the
  seconds ahead of the step, y the predicted value (rerun's 2D views draw y downwards);
- ``{name}/info``: static metadata, as markdown and as named values.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr

from aloha_gpa.data.chunk.episode import Episode, read_episode
from aloha_gpa.envs.aloha.constants import JOINT_NAMES, MAX_STAGE
from aloha_gpa.viz.recording import RecordingFile

ACT_CONTROL_HZ = 50
"""Control rate of files written by ACT's recorder, which carry no metadata."""


class RolloutLogger(RecordingFile):
    """Writes ALOHA episodes and chunk-policy rollouts to one :class:`RecordingFile`."""

    def __init__(
        self,
        path: str | os.PathLike | None,
        *,
        application_id: str = "aloha_gpa",
        jpeg_quality: int | None = 85,
    ) -> None:
        super().__init__(path, application_id=application_id)
        self.jpeg_quality = jpeg_quality
        self._name: str | None = None
        self._control_hz = 0

    def begin_episode(self, name: str, *, task: str, control_hz: int, seed: int) -> None:
        """Start an episode; its entities go under ``{name}/``."""
        self._name, self._control_hz = name, control_hz
        self._recording.log(
            f"{name}/info",
            rr.TextDocument(f"**{name}**: {task}, {control_hz} Hz, seed {seed}", media_type="text/markdown"),
            rr.AnyValues(task=task, control_hz=control_hz, seed=seed),
            static=True,
        )

    def log_step(
        self,
        step: int,
        *,
        images: dict[str, np.ndarray],
        qpos: np.ndarray,
        action: np.ndarray,
        stage: int,
        success: bool,
        chunk: np.ndarray | None = None,
    ) -> None:
        """Log one control step: (H, W, 3) uint8 images, 14-D qpos and action, an optional (k, 14) chunk."""
        name, recording = self._episode(), self._recording
        recording.set_time("step", sequence=step)
        recording.set_time("time", duration=step / self._control_hz)
        for camera, image in images.items():
            archetype = rr.Image(image)
            if self.jpeg_quality is not None:
                archetype = archetype.compress(jpeg_quality=self.jpeg_quality)
            recording.log(f"{name}/cameras/{camera}", archetype)
        for series, values in (("qpos", qpos), ("action", action)):
            for joint, value in zip(JOINT_NAMES, np.asarray(values, np.float64), strict=True):
                recording.log(f"{name}/{series}/{joint}", rr.Scalars(value))
        recording.log(f"{name}/reward/stage", rr.Scalars(float(stage)))
        recording.log(f"{name}/reward/success", rr.Scalars(float(success)))
        if chunk is not None:
            chunk = np.asarray(chunk, np.float64)
            ahead = np.arange(len(chunk)) / self._control_hz
            strips = [np.column_stack((ahead, chunk[:, joint])) for joint in range(len(JOINT_NAMES))]
            recording.log(f"{name}/chunk", rr.LineStrips2D(strips, labels=JOINT_NAMES))

    def end_episode(self, *, success: bool, strict_success: bool, max_stage: int) -> None:
        """Record the episode's outcome in its static metadata."""
        name = self._episode()
        self._recording.log(
            f"{name}/info",
            rr.AnyValues(success=success, strict_success=strict_success, max_stage=max_stage),
            static=True,
        )
        self._name = None

    def _episode(self) -> str:
        if self._name is None:
            raise RuntimeError("RolloutLogger: call begin_episode first")
        return self._name


def log_episode(episode: Episode, logger: RolloutLogger, name: str) -> None:
    """Log a recorded demonstration on the rollout layout (no chunk); the stage is the file's reward."""
    info = episode.info
    stage = np.zeros(len(episode), np.int64) if episode.reward is None else episode.reward.astype(np.int64)
    reached = np.maximum.accumulate(stage)  # success: stage MAX_STAGE reached at any step so far
    logger.begin_episode(
        name,
        task=info.task if info else "unknown (ACT file)",
        control_hz=info.control_hz if info else ACT_CONTROL_HZ,
        seed=info.seed if info else -1,
    )
    for step in range(len(episode)):
        logger.log_step(
            step,
            images={camera: frames[step] for camera, frames in episode.images.items()},
            qpos=episode.qpos[step],
            action=episode.action[step],
            stage=int(stage[step]),
            success=bool(reached[step] >= MAX_STAGE),
        )
    if info is not None:
        logger.end_episode(success=info.success, strict_success=info.strict_success, max_stage=info.max_stage)
    else:
        max_stage = int(stage.max(initial=0))
        logger.end_episode(success=max_stage >= MAX_STAGE, strict_success=False, max_stage=max_stage)


def save_episode_recording(episode_path: str | os.PathLike, out_path: str | os.PathLike) -> Path:
    """Write the episode file ``episode_path`` to the recording ``out_path``; returns ``out_path``."""
    episode = read_episode(episode_path)
    with RolloutLogger(out_path) as logger:
        log_episode(episode, logger, Path(episode_path).stem)
    return Path(out_path)


def view_episode(episode_path: str | os.PathLike) -> None:
    """Show the episode file ``episode_path`` in a newly spawned rerun viewer."""
    episode = read_episode(episode_path)
    with RolloutLogger(None) as logger:
        log_episode(episode, logger, Path(episode_path).stem)
