"""Pretraining of the GPA grasp-pose detector, and loading it for a ``gpa_*`` policy.

``pretrain_grasp`` trains :class:`GraspPoseDetector` on ``GraspDataset`` (frames before each grasp,
labelled with the gripper pose at that grasp) and writes a folder with ``model.safetensors``,
``config.json`` (settings, data, validation errors) and ``metrics.jsonl``. Validation reports
the mean position error (m) and the mean per-entry L1 error of the 6-D rotation on held-out
episodes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader, RandomSampler
from tqdm import tqdm

from aloha_gpa import batch as keys
from aloha_gpa.data import GraspDataset, episode_files, read_recording, split_episodes
from aloha_gpa.envs.aloha.constants import ARMS
from aloha_gpa.files import write_json
from aloha_gpa.models.chunk.gpa import GraspPoseDetector, grasp_loss
from aloha_gpa.training.checkpoint import CheckpointError, read_json, read_tensors, write_tensors
from aloha_gpa.training.config import GraspConfig

DETECTOR_FILE = "model.safetensors"
DETECTOR_CONFIG = "config.json"


@torch.no_grad()
def evaluate_detector(
    detector: GraspPoseDetector, dataset: GraspDataset, *, batch_size: int, bf16: bool
) -> dict[str, float]:
    """Validity accuracy and pose errors over every item of ``dataset`` (item-weighted means)."""
    device = next(detector.parameters()).device
    detector.eval()
    totals: dict[str, float] = {}
    weights: dict[str, float] = {}
    for batch in DataLoader(dataset, batch_size=batch_size):
        with torch.autocast(device.type, torch.bfloat16, enabled=bf16):
            pose, logit = detector(batch[keys.IMAGES].to(device))
        valid = batch[keys.VALID].to(device)
        _, values = grasp_loss(pose.float(), logit.float(), batch[keys.POSE].to(device), valid)
        n_valid, n_items = float(valid.sum()), float(valid.numel())
        for key, value in values.items():
            weight = n_items if key == "validity_accuracy" else n_valid
            totals[key] = totals.get(key, 0.0) + value * weight
            weights[key] = weights.get(key, 0.0) + weight
    detector.train()
    return {key: totals[key] / max(weights[key], 1.0) for key in totals}


def pretrain_grasp(
    config: GraspConfig, *, cameras: tuple[str, ...] = ("top",), show_progress: bool = True
) -> dict[str, Any]:
    """Train the detector on ``config.data``; returns the saved ``config.json`` contents."""
    recording = read_recording(config.data)
    train_files, val_files = split_episodes(
        episode_files(config.data, minimum=2), val_fraction=config.val_fraction, seed=config.seed
    )
    train_set = GraspDataset(train_files, cameras=cameras, input_size=config.input_size)
    val_set = GraspDataset(val_files, cameras=cameras, input_size=config.input_size)
    if len(train_set) == 0:
        raise ValueError(
            f"{config.data}: no grasp events in the training episodes (the grippers never close)"
        )
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(config.seed)
    detector = GraspPoseDetector(len(cameras), n_arms=train_set.n_arms).to(device)
    lines = _fit_detector(detector, train_set, config, show_progress)
    validation = evaluate_detector(detector, val_set, batch_size=config.batch_size, bf16=config.bf16)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    write_tensors(out / DETECTOR_FILE, detector.state_dict())
    (out / "metrics.jsonl").write_text("".join(line + "\n" for line in lines))
    meta = {
        "grasp": config.to_dict(),
        "recording": recording.to_dict(),
        "cameras": list(cameras),
        "input_size": list(config.input_size),
        "n_arms": train_set.n_arms,
        "train_frames": len(train_set),
        "val_frames": len(val_set),
        "validation": validation,
    }
    write_json(out / DETECTOR_CONFIG, meta)
    return meta


def _fit_detector(
    detector: GraspPoseDetector, train_set: GraspDataset, config: GraspConfig, show_progress: bool
) -> list[str]:
    """``config.steps`` AdamW steps on batches drawn with replacement; returns the metrics lines."""
    device = next(detector.parameters()).device
    optimizer = torch.optim.AdamW(detector.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sampler = RandomSampler(
        train_set, replacement=True, num_samples=config.steps * config.batch_size,
        generator=torch.Generator().manual_seed(config.seed),
    )  # fmt: skip
    lines = []
    progress = tqdm(total=config.steps, desc="pretrain grasp", unit="step", disable=not show_progress)
    detector.train()
    for step, batch in enumerate(DataLoader(train_set, batch_size=config.batch_size, sampler=sampler), 1):
        with torch.autocast(device.type, torch.bfloat16, enabled=config.bf16):
            pose, logit = detector(batch[keys.IMAGES].to(device))
        target, valid = batch[keys.POSE].to(device), batch[keys.VALID].to(device)
        loss, values = grasp_loss(pose.float(), logit.float(), target, valid)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        progress.update(1)
        progress.set_postfix(loss=f"{values['loss']:.3f}", pos_cm=f"{100 * values['position_error_m']:.1f}")
        if step % config.log_every == 0 or step == config.steps:
            lines.append(json.dumps({"step": step, **values}))
    progress.close()
    return lines


def load_detector(
    folder: str | os.PathLike | None, *, cameras: tuple[str, ...], input_size: tuple[int, int]
) -> GraspPoseDetector:
    """A pretrained detector for a ``gpa_*`` policy that sees ``cameras`` at ``input_size``."""
    if folder is None:
        raise ValueError(
            "gpa_* policies need a pretrained grasp detector: run `aloha-gpa pretrain-grasp --data DIR` "
            "and pass --grasp-checkpoint FOLDER, or add --pretrain-grasp to run it first"
        )
    folder = Path(folder)
    meta = read_json(folder / DETECTOR_CONFIG)
    if meta.get("kind") == "keyframe":
        raise CheckpointError(
            f"{folder / DETECTOR_CONFIG}: a Panda keyframe grasp detector; ALOHA's gpa_* policies need "
            "one pretrained on ALOHA demos"
        )
    trained_size = meta.get("input_size", meta.get("image_size", ()))  # (its name before input_size)
    if tuple(meta.get("cameras", ())) != tuple(cameras) or tuple(trained_size) != tuple(input_size):
        raise CheckpointError(
            f"{folder / DETECTOR_CONFIG}: detector trained on cameras {meta.get('cameras')} at "
            f"{trained_size}, the policy uses {list(cameras)} at {list(input_size)}"
        )
    # detectors saved before "n_arms" was recorded are ALOHA's (left, right)
    detector = GraspPoseDetector(len(cameras), n_arms=meta.get("n_arms", len(ARMS)))
    missing, unexpected = detector.load_state_dict(read_tensors(folder / DETECTOR_FILE), strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{folder / DETECTOR_FILE}: not a grasp detector "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    return detector
