"""The label ceiling: what a learner that fits the keyframe labels perfectly would do, replayed.

For one demo, the training inputs (``data.keyframe.dataset.keyframe_pairs``) are grouped by the
keyframes reached at the input frame (the episode's keyframe steps at or before it: the ``t``
channel of the proprio; evaluation's step ``g`` sees the scene after ``g`` keyframes). A learner
that fits its labels exactly gives each group the loss-optimal prediction of the group's labels:

- translation: the minimiser of a soft-label cross entropy is the mean soft label, so the coarse
  point is the decoded mean of the coarse labels, and the fine point the decoded mean of the fine
  labels zoomed around that coarse point (as at test time);
- rotation: per Euler axis the most frequent bin among the labels that agree with the bins already
  chosen (the heads predict x, then y given x, then z given both);
- gripper and collision flags: the majority.

Those predictions, stepped through the keyframe environment from the demo's seed and variation,
must solve the task: labels (or a quantisation) that cannot caps every policy trained on them.
Labels that pair an input with several keyframes mix them here, as they do in training.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from aloha_gpa.data.keyframe.dataset import KeyframeTimeline, keyframe_pairs
from aloha_gpa.data.keyframe.generate import image_steps
from aloha_gpa.envs.panda.scripted import ScriptResult
from aloha_gpa.evaluation.keyframe.oracle import ReplayRecord, replay
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.heatmap import decode, soft_labels
from aloha_gpa.models.keyframe.render import place_in_cube, points_to_world, unzoom
from aloha_gpa.rotation_bins import bins_to_quaternion, quaternion_to_bins


@dataclass(frozen=True)
class ScriptTimeline:
    """A scripted run as its recording would label it (images every ``image_every`` frames)."""

    keyframe_steps: np.ndarray
    keyframe_actions: np.ndarray
    image_steps: np.ndarray
    frames: int

    def __len__(self) -> int:
        return self.frames

    @classmethod
    def of(cls, script: ScriptResult, image_every: int = 10) -> ScriptTimeline:
        steps = list(script.keyframe_steps)
        images = image_steps(script.frames, steps, image_every)
        return cls(np.array(steps), np.asarray(script.keyframe_actions), images, script.frames)


Pairs = Callable[[KeyframeTimeline, int], list[tuple[int, int]]]


def label_groups(
    timeline: KeyframeTimeline, pairs: Pairs = keyframe_pairs, every: int = 10
) -> list[np.ndarray]:
    """Per number of keyframes reached (0 .. K-1), the indices of the target keyframes of the
    inputs that have reached that many, repeats kept (a group can be empty)."""
    steps = np.asarray(timeline.keyframe_steps)
    groups: list[list[int]] = [[] for _ in steps]
    for step, keyframe in pairs(timeline, every):
        reached = int(np.searchsorted(steps, step, side="right"))
        if reached < len(groups) and keyframe >= 0:
            groups[reached].append(keyframe)
    return [np.array(group, dtype=int) for group in groups]


def optimal_position(positions: np.ndarray, config: KeyframeConfig) -> np.ndarray:
    """The decoded mean soft label of world ``positions`` (N, 3): coarse, then fine around it."""
    world = torch.as_tensor(positions, dtype=torch.float32)
    _, _, centre, scale = place_in_cube(world[None], config.bounds)
    target = (world - centre) * scale
    point = _decoded_mean(target, config)
    if not config.coarse_only:
        fine = _decoded_mean(config.zoom_factor * (target - point), config)
        point = unzoom(fine[:, None], point, config.zoom_factor)[:, 0]
    return points_to_world(point, centre, scale)[0].numpy().astype(np.float64)


def _decoded_mean(targets: torch.Tensor, config: KeyframeConfig) -> torch.Tensor:
    mean = soft_labels(targets, config.resolution, config.heatmap_sigma).mean(dim=0, keepdim=True)
    return decode(mean.clamp_min(1e-30).log())  # softmax(log p) = p


def optimal_bins(bins: np.ndarray) -> np.ndarray:
    """The autoregressive majority of rotation bins (N, 3): x, then y among those with that x, ..."""
    chosen, rows = [], np.asarray(bins, dtype=int)
    for axis in range(3):
        value = int(np.bincount(rows[:, axis]).argmax())
        chosen.append(value)
        rows = rows[rows[:, axis] == value]
    return np.array(chosen)


def _majority(flags: np.ndarray) -> float:
    return float(np.bincount(np.round(flags).astype(int), minlength=2).argmax())


def ceiling_actions(
    timeline: KeyframeTimeline, config: KeyframeConfig, pairs: Pairs = keyframe_pairs, every: int = 10
) -> np.ndarray:
    """The loss-optimal 9-D action of each group of :func:`label_groups` (G, 9), in order; the
    actions stop before the first group without inputs."""
    actions = []
    for group in label_groups(timeline, pairs, every):
        if not len(group):
            break
        labels = np.asarray(timeline.keyframe_actions)[group]
        position = optimal_position(labels[:, :3], config)
        bins = optimal_bins(
            quaternion_to_bins(labels[:, 3:7].astype(np.float64), config.rotation_resolution_deg)
        )
        quaternion = bins_to_quaternion(bins[None], config.rotation_resolution_deg)[0]
        actions.append(
            np.concatenate([position, quaternion, [_majority(labels[:, 7]), _majority(labels[:, 8])]])
        )
    return np.array(actions).reshape(-1, 9)


def ceiling_replay(
    env,
    timeline: KeyframeTimeline,
    config: KeyframeConfig,
    *,
    index: int,
    seed: int,
    variation: int,
    pairs: Pairs = keyframe_pairs,
) -> ReplayRecord:
    """The ceiling of one demo: its :func:`ceiling_actions` stepped through ``env`` (a
    ``KeyframeEnv``) reset with the demo's ``seed`` and ``variation``."""
    return replay(env, index, seed, variation, ceiling_actions(timeline, config, pairs))
