"""Policy families: what the one trainer needs to know about chunked-action and keyframe policies.

The trainer (optimiser, schedule, batch order, validation, checkpoints, resume, DDP) is shared;
a family supplies the data description saved with a run, the train / validation datasets, and
how the policy is built for training and rebuilt from a checkpoint:

- ``chunk``: ``act``, ``ram``, ``gpa_act``, ``gpa_ram`` on one ALOHA data folder (a
  :class:`~aloha_gpa.data.Recording`, ``DemoDataset``, the train set's normaliser);
- ``keyframe``: ``rvt2``, ``c2f_ram``, ``c_ram``, ``gpa_rvt2``, ``gpa_c2f_ram`` on Panda task
  folders (a :class:`~aloha_gpa.data.keyframe_recording.KeyframeRecording`, ``KeyframeDataset``,
  sampled task-uniformly, split per task; the ``gpa_*`` with a pretrained keyframe detector).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from torch import nn
from torch.utils.data import Dataset

from aloha_gpa.data import (
    DemoDataset,
    Recording,
    episode_files,
    normalization_stats,
    read_recording,
    split_episodes,
)
from aloha_gpa.data.keyframe_dataset import KeyframeDataset, keyframe_files, split_per_task
from aloha_gpa.data.keyframe_recording import KeyframeRecording, read_keyframe_recording
from aloha_gpa.data.lerobot_dataset import is_lerobot_folder, lerobot_demo_sets
from aloha_gpa.models import Normalizer, build_policy
from aloha_gpa.models.discrete.grasp import KeyframeGraspDetector, detector_config, mismatched_fields
from aloha_gpa.models.discrete.policy import KeyframePolicy, is_gpa
from aloha_gpa.models.gpa import GraspPoseDetector
from aloha_gpa.training.config import TrainConfig
from aloha_gpa.training.grasp import load_detector
from aloha_gpa.training.keyframe_grasp import load_keyframe_detector


@dataclass
class TrainingData:
    """A family's datasets and what building its policy needs from them (the normaliser)."""

    train: Dataset
    val: Dataset
    normalizer: Normalizer | None = None


class Family(Protocol):
    """What a policy family supplies to the trainer and to ``load_policy``."""

    name: str
    loss_label: str

    def read_recording(self, config: TrainConfig) -> Any: ...
    def recording_from_dict(self, values: dict[str, Any]) -> Any: ...
    def datasets(self, config: TrainConfig, recording: Any) -> TrainingData: ...
    def build(self, config: TrainConfig, data: TrainingData) -> nn.Module: ...
    def rebuild(self, config: TrainConfig) -> nn.Module: ...
    def info(self, config: TrainConfig, recording: Any) -> dict[str, Any]: ...


class ChunkFamily:
    """ALOHA's chunked-action policies."""

    name = "chunk"
    loss_label = "loss (L1 + KL)"

    def read_recording(self, config: TrainConfig) -> Recording:
        return read_recording(config.data)

    def recording_from_dict(self, values: dict[str, Any]) -> Recording:
        return Recording.from_dict(values)

    def datasets(self, config: TrainConfig, recording: Recording) -> TrainingData:
        """Train and validation sets (split by episode, seeded) and the train set's normaliser."""
        cameras = config.model.act.cameras
        missing = [c for c in cameras if c not in recording.env.cameras]
        if missing:
            raise ValueError(
                f"cameras: {missing} not recorded in {config.data} (has {list(recording.env.cameras)})"
            )
        chunk, size = config.model.act.chunk_size, config.image_size
        if is_lerobot_folder(config.data):  # frames decoded from its videos, held in memory
            sets = lerobot_demo_sets(config.data, chunk_size=chunk, cameras=tuple(cameras), image_size=size,
                                     val_fraction=config.val_fraction, seed=config.seed)  # fmt: skip
            return TrainingData(sets.train, sets.val, Normalizer.from_stats(sets.stats))
        train_files, val_files = split_episodes(
            episode_files(config.data, minimum=2), val_fraction=config.val_fraction, seed=config.seed
        )
        return TrainingData(
            DemoDataset(train_files, chunk_size=chunk, cameras=cameras, image_size=size),
            DemoDataset(val_files, chunk_size=chunk, cameras=cameras, image_size=size),
            Normalizer.from_stats(normalization_stats(train_files)),
        )

    def build(self, config: TrainConfig, data: TrainingData) -> nn.Module:
        detector = None
        if config.policy.startswith("gpa_"):
            cameras = config.model.act.cameras
            detector = load_detector(config.grasp_checkpoint, cameras=cameras, image_size=config.image_size)
        return build_policy(config.policy, config.model, data.normalizer, detector)

    def rebuild(self, config: TrainConfig) -> nn.Module:
        """An untrained policy of the checkpoint's shape (its state_dict fills it)."""
        act = config.model.act
        detector = None
        if config.policy.startswith("gpa_"):  # its trunk's weights come with the policy's state_dict
            detector = GraspPoseDetector(len(act.cameras))  # (the head, which knows the arms, is dropped)
        normalizer = Normalizer.identity(act.state_size, act.action_size)
        return build_policy(config.policy, config.model, normalizer, detector)

    def info(self, config: TrainConfig, recording: Recording) -> dict[str, Any]:
        return {
            "env": recording.env,
            "cameras": tuple(config.model.act.cameras),
            "image_size": tuple(config.image_size),
            "data": str(recording.folder),
        }


class KeyframeFamily:
    """The Panda suite's keyframe policies."""

    name = "keyframe"
    loss_label = "loss (heatmap CE + rotation, gripper, collision CE)"

    def read_recording(self, config: TrainConfig) -> KeyframeRecording:
        return read_keyframe_recording(config.data, config.tasks)

    def recording_from_dict(self, values: dict[str, Any]) -> KeyframeRecording:
        return KeyframeRecording.from_dict(values)

    def datasets(self, config: TrainConfig, recording: KeyframeRecording) -> TrainingData:
        """Episodes split per task (seeded), so every task is in both sets; task-uniform items."""
        files = keyframe_files([Path(folder) for folder in config.data], recording.tasks)
        train_files, val_files = split_per_task(files, config.val_fraction, config.seed)
        settings = {"cameras": config.model.cameras, "max_points": config.model.max_points}
        settings |= {"bounds": config.model.bounds, "seed": config.seed}
        return TrainingData(KeyframeDataset(train_files, **settings), KeyframeDataset(val_files, **settings))

    def build(self, config: TrainConfig, data: TrainingData) -> nn.Module:
        """The policy; a GPA policy with its pretrained detector's fine stage, frozen."""
        grasp = None
        if is_gpa(config.policy):
            detector, _ = load_keyframe_detector(config.grasp_checkpoint)
            mismatched = mismatched_fields(config.model, detector.config)
            if mismatched:
                raise ValueError(
                    f"{config.grasp_checkpoint}: the detector's views differ from the policy's "
                    f"(policy, detector): {mismatched}; pretrain it with the policy's preset and cameras"
                )
            grasp = detector.frozen_stage()
        return KeyframePolicy(config.policy, config.model, bf16=config.bf16, grasp=grasp)

    def rebuild(self, config: TrainConfig) -> nn.Module:
        """An untrained policy of the checkpoint's shape (its state_dict, detector included, fills it)."""
        grasp = None
        if is_gpa(config.policy):
            grasp = KeyframeGraspDetector(detector_config(config.model)).frozen_stage()
        return KeyframePolicy(config.policy, config.model, bf16=config.bf16, grasp=grasp)

    def info(self, config: TrainConfig, recording: KeyframeRecording) -> dict[str, Any]:
        return {
            "env": recording.env,
            "tasks": recording.tasks,
            "cameras": tuple(config.model.cameras),
            "image_size": tuple(recording.env.image_size),
            "data": list(recording.folders),
        }


CHUNK, KEYFRAME = ChunkFamily(), KeyframeFamily()


def family_of(config: TrainConfig) -> Family:
    """The family a training configuration's policy belongs to."""
    return KEYFRAME if config.is_keyframe else CHUNK
