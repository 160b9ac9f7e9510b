"""The chunk family for the shared trainer: ALOHA data folders (ours or LeRobot's), ``DemoDataset``,
the train set's normaliser, and GPA's pretrained grasp trunk for the ``gpa_*`` policies."""

from __future__ import annotations

from typing import Any

from torch import nn

from aloha_gpa.data import (
    DemoDataset,
    Recording,
    episode_files,
    normalization_stats,
    read_recording,
    split_episodes,
)
from aloha_gpa.data.lerobot.dataset import is_lerobot_folder, lerobot_demo_sets
from aloha_gpa.models import Normalizer, build_policy
from aloha_gpa.models.chunk.gpa import GraspPoseDetector
from aloha_gpa.training.chunk.grasp import load_detector
from aloha_gpa.training.config import TrainConfig
from aloha_gpa.training.data import TrainingData


class ChunkFamily:
    """ALOHA's chunk policies."""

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
        chunk, size = config.model.act.chunk_size, config.input_size
        if is_lerobot_folder(config.data):  # frames decoded from its videos, held in memory
            sets = lerobot_demo_sets(config.data, chunk_size=chunk, cameras=tuple(cameras), input_size=size,
                                     val_fraction=config.val_fraction, seed=config.seed)  # fmt: skip
            return TrainingData(sets.train, sets.val, Normalizer.from_stats(sets.stats))
        train_files, val_files = split_episodes(
            episode_files(config.data, minimum=2), val_fraction=config.val_fraction, seed=config.seed
        )
        return TrainingData(
            DemoDataset(train_files, chunk_size=chunk, cameras=cameras, input_size=size),
            DemoDataset(val_files, chunk_size=chunk, cameras=cameras, input_size=size),
            Normalizer.from_stats(normalization_stats(train_files)),
        )

    def build(self, config: TrainConfig, data: TrainingData) -> nn.Module:
        detector = None
        if config.policy.startswith("gpa_"):
            cameras = config.model.act.cameras
            detector = load_detector(config.grasp_checkpoint, cameras=cameras, input_size=config.input_size)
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
            "input_size": tuple(config.input_size),
            "data": str(recording.folder),
        }
