"""Scripted demonstrations, the HDF5 episode format, data folders and the training datasets."""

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
from aloha_gpa.data.recordings import Recording, episode_files, read_recording
from aloha_gpa.data.stats import normalization_stats

__all__ = [
    "DemoDataset",
    "Episode",
    "EpisodeFormatError",
    "EpisodeInfo",
    "EpisodeSummary",
    "GraspDataset",
    "GripperKinematics",
    "Recording",
    "episode_files",
    "grasp_events",
    "normalization_stats",
    "read_episode",
    "read_recording",
    "split_episodes",
    "summarize_episode",
    "write_episode",
]
