"""Training: presets, the resumable (and DDP) trainer, grasp pretraining, checkpoints."""

from aloha_gpa.training.checkpoint import CheckpointError
from aloha_gpa.training.chunk.grasp import load_detector, pretrain_grasp
from aloha_gpa.training.config import (
    PRESETS,
    GraspConfig,
    TrainConfig,
    make_grasp_config,
    make_keyframe_train_config,
    make_train_config,
)
from aloha_gpa.training.loading import load_policy
from aloha_gpa.training.trainer import TrainSummary, load_run_config, train

__all__ = [
    "PRESETS",
    "CheckpointError",
    "GraspConfig",
    "TrainConfig",
    "TrainSummary",
    "load_detector",
    "load_policy",
    "load_run_config",
    "make_grasp_config",
    "make_keyframe_train_config",
    "make_train_config",
    "pretrain_grasp",
    "train",
]
