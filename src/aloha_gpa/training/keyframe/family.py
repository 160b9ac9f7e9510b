"""The keyframe family for the shared trainer: Panda task folders, ``KeyframeDataset`` (sampled
task-uniformly, split per task), and the pretrained keyframe detector of the ``gpa_*`` policies."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch import nn

from aloha_gpa.data.keyframe.dataset import KeyframeDataset, keyframe_files, split_per_task
from aloha_gpa.data.keyframe.recording import KeyframeRecording, read_keyframe_recording
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector, detector_config, mismatched_fields
from aloha_gpa.models.keyframe.policy import KeyframePolicy, is_gpa
from aloha_gpa.training.config import TrainConfig
from aloha_gpa.training.data import TrainingData
from aloha_gpa.training.keyframe.grasp import load_keyframe_detector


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
            "data": list(recording.folders),
        }
