"""Which stage of a keyframe policy fails: its errors on the (input, next keyframe) pairs it trained on.

Success in the keyframe environment says whether a policy solves a task, not why it does not. This
measures each stage against the labels, with no environment: on every distinct input of the given
episodes (each input frame once, paired with its next keyframe), the share whose decoded position
lies within 1 cm of the target with the right gripper state, for

- the coarse point (the zoom centre the fine stage is given at test time),
- the fine stage zoomed at the true keyframe (the fine stage alone),
- the fine stage zoomed at the true keyframe plus noise drawn as in training,
- the whole pipeline (also per target keyframe: its index in the demo's chain),

with the median position errors (the coarse one also across and along z), the share of coarse
points inside the box of zoom centres the fine stage was trained on (a coarse point outside it
gives the fine stage a view it never saw), the share whose three rotation bins all lie within one
bin of the target's, and the gripper and collision flags' accuracies. A policy with a good fine
stage and a coarse point outside its reach fails in the coarse stage; one within reach but wrong
in rotation fails in the rotation head; and so on.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import default_collate
from tqdm import tqdm

from aloha_gpa.data.keyframe.dataset import KeyframeDataset, episode_task, keyframe_files, split_per_task
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.rotation_bins import quaternion_to_bins
from aloha_gpa.training.trainer import load_run_config

WITHIN_M = 0.01
"""An input counts as solved when its decoded position is this close and its gripper state right."""


def training_files(run: str | os.PathLike) -> list[Path]:
    """A run folder's training episodes: its data split again with the run's own fraction and seed."""
    config = load_run_config(run)
    files = keyframe_files([Path(folder) for folder in config.data], config.tasks)
    return split_per_task(files, config.val_fraction, config.seed)[0]


def zoom_reach_m(config: KeyframeConfig) -> float:
    """Metres per axis by which training moves the fine stage's zoom centre off the target at most."""
    extent = max(high - low for low, high in zip(config.bounds[:3], config.bounds[3:], strict=True))
    return config.zoom_noise * extent  # training: 2 * zoom_noise cube units, 2 / extent cube units a metre


def offline_metrics(policy, files: Sequence[Path], batch_size: int = 8, seed: int = 0) -> dict[str, Any]:
    """The per-stage errors (module docstring) of ``policy`` on every distinct input of ``files``.

    ``policy`` is a :class:`~aloha_gpa.models.keyframe.policy.KeyframePolicy` (anything with its
    ``config`` and ``predict(batch, zoom_centre=None)``); ``seed`` draws the zoom noise.
    """
    config = policy.config
    dataset = KeyframeDataset(
        list(files),
        cameras=config.cameras,
        max_points=config.max_points,
        bounds=config.bounds,
        task_uniform=False,
    )
    indices, keyframes = _distinct_inputs(dataset)
    reach = zoom_reach_m(config)
    generator = torch.Generator().manual_seed(seed)
    errors: dict[str, list] = {"coarse": [], "fine": [], "fine_noisy": [], "pipeline": []}
    coarse_offsets, rotation, gripper, collision = [], [], [], []
    for start in tqdm(range(0, len(indices), batch_size), desc="offline", unit="batch"):
        batch = default_collate([dataset[i] for i in indices[start : start + batch_size]])
        predicted = policy.predict(batch)
        fine = policy.predict(batch, zoom_centre=batch["position"])
        uniform = torch.rand(batch["position"].shape, generator=generator, dtype=batch["position"].dtype)
        fine_noisy = policy.predict(batch, zoom_centre=batch["position"] + (uniform * 2 - 1) * reach)
        target = batch["position"].numpy()
        coarse_offsets += list(predicted.zoom_centre.numpy() - target)
        errors["fine"] += list(np.linalg.norm(fine.position.numpy() - target, axis=1))
        errors["fine_noisy"] += list(np.linalg.norm(fine_noisy.position.numpy() - target, axis=1))
        errors["pipeline"] += list(np.linalg.norm(predicted.position.numpy() - target, axis=1))
        bins = quaternion_to_bins(batch["quaternion"].double().numpy(), config.rotation_resolution_deg)
        off = np.abs(predicted.rotation_bins.numpy() - bins) % config.n_bins
        rotation += list(np.minimum(off, config.n_bins - off).max(axis=1) <= 1)
        gripper += list(predicted.gripper_open.numpy() == batch["gripper_open"].numpy())
        collision += list(predicted.ignore_collisions.numpy() == batch["ignore_collisions"].numpy())
    right_gripper = np.array(gripper)
    offsets, keyframe_of = np.abs(np.array(coarse_offsets)), np.array(keyframes)
    errors["coarse"] = list(np.linalg.norm(offsets, axis=1))
    result: dict[str, Any] = {"inputs": len(indices)}
    for stage, values in errors.items():
        distances = np.array(values)
        result[f"{stage}_within_1cm"] = float(np.mean((distances <= WITHIN_M) & right_gripper))
        result[f"{stage}_median_error_m"] = float(np.median(distances))
    pipeline_solved = (np.array(errors["pipeline"]) <= WITHIN_M) & right_gripper
    result |= {
        "coarse_in_zoom_reach": float(np.mean(offsets.max(axis=1) <= reach)),
        "coarse_median_error_xy_m": float(np.median(np.linalg.norm(offsets[:, :2], axis=1))),
        "coarse_median_error_z_m": float(np.median(offsets[:, 2])),
        "pipeline_within_1cm_by_keyframe": {
            str(k): float(np.mean(pipeline_solved[keyframe_of == k])) for k in np.unique(keyframe_of)
        },
        "rotation_within_1_bin": float(np.mean(rotation)),
        "gripper_accuracy": float(np.mean(gripper)),
        "collision_accuracy": float(np.mean(collision)),
    }
    return result


def _distinct_inputs(dataset: KeyframeDataset) -> tuple[list[int], list[int]]:
    """The dataset index of each input frame's first pair, and the chain index of its target keyframe."""
    seen, indices, keyframes = set(), [], []
    for index in range(len(dataset)):
        _, item = dataset.locate(index)
        if (item.episode, item.step) not in seen:
            seen.add((item.episode, item.step))
            indices.append(index)
            keyframes.append(item.keyframe)
    return indices, keyframes


def offline_metrics_per_task(policy, files: Sequence[Path], **kwargs: Any) -> dict[str, dict[str, Any]]:
    """:func:`offline_metrics` of each task's episodes among ``files`` (by the files' task), task order."""
    by_task: dict[str, list[Path]] = {}
    for path in files:
        by_task.setdefault(episode_task(path), []).append(path)
    return {task: offline_metrics(policy, paths, **kwargs) for task, paths in sorted(by_task.items())}
