"""Training both families: presets, the one resumable (and DDP) trainer, grasp-detector pretraining
(ALOHA's and the keyframe one), checkpoints and ``load_policy``."""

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
from aloha_gpa.training.keyframe.grasp import (
    KeyframeGraspConfig,
    load_keyframe_detector,
    make_keyframe_grasp_config,
    pretrain_keyframe_grasp,
)
from aloha_gpa.training.loading import load_policy
from aloha_gpa.training.trainer import TrainSummary, load_run_config, train

__all__ = [
    "PRESETS",
    "CheckpointError",
    "GraspConfig",
    "KeyframeGraspConfig",
    "TrainConfig",
    "TrainSummary",
    "load_detector",
    "load_keyframe_detector",
    "load_policy",
    "load_run_config",
    "make_grasp_config",
    "make_keyframe_grasp_config",
    "make_keyframe_train_config",
    "make_train_config",
    "pretrain_grasp",
    "pretrain_keyframe_grasp",
    "train",
]
