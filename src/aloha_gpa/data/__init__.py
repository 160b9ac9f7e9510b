"""Scripted demonstrations, the HDF5 episode format and the training datasets."""

from aloha_gpa.data.dataset import DemoDataset, GraspDataset, split_episodes
from aloha_gpa.data.episode import (
    Episode,
    EpisodeFormatError,
    EpisodeInfo,
    EpisodeSummary,
    read_episode,
    summarize_episode,
    write_episode,
)
from aloha_gpa.data.grasps import GripperKinematics, grasp_events
from aloha_gpa.data.stats import Normalizer

__all__ = [
    "DemoDataset",
    "Episode",
    "EpisodeFormatError",
    "EpisodeInfo",
    "EpisodeSummary",
    "GraspDataset",
    "GripperKinematics",
    "Normalizer",
    "grasp_events",
    "read_episode",
    "split_episodes",
    "summarize_episode",
    "write_episode",
]
