"""Both families' data: scripted demonstrations, their HDF5 episode files, data folders and the
training datasets (ALOHA's chunk episodes, the Panda suite's keyframe episodes, LeRobot interop)."""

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
from aloha_gpa.data.keyframe.dataset import KeyframeDataset, keyframe_files, split_per_task
from aloha_gpa.data.keyframe.episode import KeyframeEpisode, read_keyframe_episode, write_keyframe_episode
from aloha_gpa.data.keyframe.recording import KeyframeRecording, read_keyframe_recording

__all__ = [
    "DemoDataset",
    "Episode",
    "EpisodeFormatError",
    "EpisodeInfo",
    "EpisodeSummary",
    "GraspDataset",
    "GripperKinematics",
    "KeyframeDataset",
    "KeyframeEpisode",
    "KeyframeRecording",
    "Recording",
    "episode_files",
    "grasp_events",
    "keyframe_files",
    "normalization_stats",
    "read_episode",
    "read_keyframe_episode",
    "read_keyframe_recording",
    "read_recording",
    "split_episodes",
    "split_per_task",
    "summarize_episode",
    "write_episode",
    "write_keyframe_episode",
]
