"""Rerun recordings of demonstrations and rollouts: ``chunk`` for ALOHA episodes, ``keyframe`` for Panda
keyframe episodes and keyframe-policy rollouts (virtual views, heatmaps, predicted poses)."""

from aloha_gpa.viz.chunk import RolloutLogger, log_episode, save_episode_recording, view_episode
from aloha_gpa.viz.keyframe import (
    KeyframeRolloutLogger,
    log_keyframe_episode,
    save_keyframe_recording,
    view_keyframe_episode,
)

__all__ = [
    "KeyframeRolloutLogger",
    "RolloutLogger",
    "log_episode",
    "log_keyframe_episode",
    "save_episode_recording",
    "save_keyframe_recording",
    "view_episode",
    "view_keyframe_episode",
]
