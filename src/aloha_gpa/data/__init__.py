"""Scripted demonstrations, the HDF5 episode format, data folders and the training datasets."""

from aloha_gpa.data.chunk.dataset import DemoDataset, GraspDataset
from aloha_gpa.data.chunk.episode import (
    Episode,
    EpisodeInfo,
    EpisodeSummary,
    read_episode,
    summarize_episode,
    write_episode,
)
from aloha_gpa.data.chunk.grasps import GripperKinematics, grasp_events
from aloha_gpa.data.chunk.recordings import Recording, episode_files, read_recording
from aloha_gpa.data.chunk.stats import normalization_stats
from aloha_gpa.data.folders import split_episodes
from aloha_gpa.data.hdf5 import EpisodeFormatError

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
