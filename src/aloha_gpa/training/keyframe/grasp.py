"""Pretraining the keyframe grasp detector on Panda demos (``aloha-gpa pretrain-grasp`` on Panda data).

A detector folder holds ``config.json`` (``kind: "keyframe"``, the detector's
:class:`~aloha_gpa.models.keyframe.config.KeyframeConfig`, the training settings, the recording,
the validation errors), ``model.safetensors`` and ``metrics.jsonl``. Validation: on held-out
episodes (split per task), the decoded grasp position's error (mm) and the rotation error (deg)
where a grasp is pending, and the accuracy of the pending prediction, per task and overall.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Subset
from tqdm import tqdm

from aloha_gpa.data.keyframe.dataset import KeyframeDataset, grasp_pairs, keyframe_files, split_per_task
from aloha_gpa.data.keyframe.recording import read_keyframe_recording
from aloha_gpa.files import write_json
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector, grasp_errors
from aloha_gpa.precision import NATIVE, resolve_bf16
from aloha_gpa.training.checkpoint import (
    CheckpointError,
    optimizer_from_files,
    optimizer_to_files,
    read_json,
    read_tensors,
    write_tensors,
)
from aloha_gpa.training.config import preset_keyframe_model
from aloha_gpa.training.data import StepBatchSampler

DETECTOR_FILE = "model.safetensors"
DETECTOR_CONFIG = "config.json"
RESUME = "resume"
"""Subfolder of an interrupted pretraining's state (removed when it finishes)."""
KIND = "keyframe"
"""``config.json``'s ``kind``: tells a keyframe detector from an ALOHA one."""

_TRAINING = {
    "paper": {
        "steps": 40_000,
        "batch_size": 24,
        "lr": 1e-4,
        "bf16": False,
        "log_every": 50,
        "checkpoint_every": 2000,
    },
    "cpu": {
        "steps": 3000,
        "batch_size": 8,
        "lr": 3e-4,
        "bf16": NATIVE,
        "log_every": 25,
        "checkpoint_every": 250,
    },
    "smoke": {"steps": 4, "batch_size": 2, "lr": 1e-3, "bf16": False, "log_every": 1, "checkpoint_every": 1},
}


@dataclass
class KeyframeGraspConfig:
    """Pretraining of the keyframe grasp detector.

    Attributes:
        data: task folders or their parent; tasks: the tasks used (``None``: all found).
        out: the detector folder. model: the detector's architecture (``rvt2`` bodies).
        preset, steps, batch_size, lr, weight_decay, val_fraction, seed, bf16, log_every: as
            :class:`~aloha_gpa.training.config.GraspConfig`.
        checkpoint_every: period (steps) of the resumable state an interrupted run continues from.
    """

    data: tuple[str, ...]
    out: str
    model: KeyframeConfig
    tasks: tuple[str, ...] | None = None
    preset: str = "cpu"
    steps: int = 3000
    batch_size: int = 8
    lr: float = 3e-4
    weight_decay: float = 1e-4
    val_fraction: float = 0.1
    seed: int = 0
    bf16: bool | str = NATIVE
    log_every: int = 25
    checkpoint_every: int = 250

    def __post_init__(self) -> None:
        bad = {
            name: getattr(self, name)
            for name in ("steps", "batch_size", "lr", "log_every", "checkpoint_every")
            if getattr(self, name) <= 0
        }
        if bad:
            raise ValueError(f"KeyframeGraspConfig: expected positive values, got {bad}")
        self.bf16 = resolve_bf16(self.bf16)
        self.data = tuple(str(folder) for folder in self.data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def make_keyframe_grasp_config(
    data: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    tasks: Sequence[str] | None = None,
    preset: str = "cpu",
    **overrides: Any,
) -> KeyframeGraspConfig:
    """The preset's detector (the keyframe policies' sizes) and schedule, with non-None overrides."""
    recording = read_keyframe_recording(data, tasks)
    model = KeyframeConfig(network="rvt2", cameras=recording.env.cameras, **preset_keyframe_model(preset))
    values = {**_TRAINING[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return KeyframeGraspConfig(
        data=tuple(map(str, data)), out=str(out), model=model, tasks=recording.tasks, preset=preset, **values
    )


def _datasets(config: KeyframeGraspConfig) -> tuple[KeyframeDataset, KeyframeDataset]:
    files = keyframe_files([Path(folder) for folder in config.data], config.tasks)
    train_files, val_files = split_per_task(files, config.val_fraction, config.seed)
    settings = {"cameras": config.model.cameras, "max_points": config.model.max_points, "seed": config.seed}
    settings |= {"bounds": config.model.bounds, "pairs": grasp_pairs}
    return KeyframeDataset(train_files, **settings), KeyframeDataset(val_files, **settings)


@torch.no_grad()
def evaluate_keyframe_detector(
    detector: KeyframeGraspDetector, dataset: KeyframeDataset, batch_size: int
) -> dict[str, Any]:
    """Mean position (mm) / rotation (deg) errors where a grasp is pending, pending accuracy;
    overall and per task, over every distinct item of ``dataset`` (each once)."""
    was_training = detector.training
    detector.eval()
    rows: dict[str, list] = {"task": [], "position": [], "rotation": [], "pending": [], "correct": []}
    for batch in DataLoader(Subset(dataset, distinct_items(dataset)), batch_size=batch_size):
        errors = grasp_errors(detector.predict(batch), batch)
        rows["task"] += batch["task"].tolist()
        rows["position"] += errors["position_error_m"].tolist()
        rows["rotation"] += errors["rotation_error_deg"].tolist()
        rows["pending"] += errors["pending"].tolist()
        rows["correct"] += errors["pending_correct"].tolist()
    detector.train(was_training)
    table = {key: np.asarray(values) for key, values in rows.items()}
    per_task = {name: _summarise(table, table["task"] == index) for index, name in enumerate(dataset.tasks)}
    return {**_summarise(table, np.ones(len(table["task"]), dtype=bool)), "tasks": per_task}


def distinct_items(dataset: KeyframeDataset) -> list[int]:
    """One dataset index per distinct item (task-uniform indexing repeats the smaller tasks')."""
    seen, indices = set(), []
    for index in range(len(dataset)):
        located = dataset.locate(index)
        if located not in seen:
            seen.add(located)
            indices.append(index)
    return indices


def _summarise(table: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, float | int | None]:
    pending = rows & table["pending"].astype(bool)

    def mean(values: np.ndarray) -> float | None:
        return float(values.mean()) if len(values) else None

    position = mean(table["position"][pending])
    return {
        "position_error_mm": None if position is None else 1000 * position,
        "rotation_error_deg": mean(table["rotation"][pending]),
        "pending_accuracy": mean(table["correct"][rows].astype(float)),
        "pending_samples": int(pending.sum()),
        "samples": int(rows.sum()),
    }


def pretrain_keyframe_grasp(config: KeyframeGraspConfig, *, show_progress: bool = True) -> dict[str, Any]:
    """Train the detector on ``config.data``; returns the saved ``config.json`` contents."""
    recording = read_keyframe_recording(config.data, config.tasks)
    train_set, val_set = _datasets(config)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(config.seed)
    detector = KeyframeGraspDetector(config.model, bf16=config.bf16).to(device)
    lines = _fit(detector, train_set, config, show_progress)
    validation = evaluate_keyframe_detector(detector, val_set, config.batch_size)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    write_tensors(out / DETECTOR_FILE, detector.state_dict())
    (out / "metrics.jsonl").write_text("".join(line + "\n" for line in lines))
    meta = {
        "kind": KIND,
        "grasp": config.to_dict(),
        "model": config.model.to_dict(),
        "recording": recording.to_dict(),
        "train_items": len(train_set),
        "val_items": len(val_set),
        "validation": validation,
    }
    write_json(out / DETECTOR_CONFIG, meta)
    shutil.rmtree(out / RESUME, ignore_errors=True)
    return meta


def _save_resume(
    out: Path,
    detector: nn.Module,
    optimizer: torch.optim.Optimizer,
    step: int,
    lines: list[str],
    config: KeyframeGraspConfig,
) -> None:
    """The pretraining's state at ``step`` in ``out/resume`` (built beside it, then renamed)."""
    building, folder = out / f".{RESUME}.building", out / RESUME
    shutil.rmtree(building, ignore_errors=True)
    building.mkdir(parents=True)
    write_tensors(building / DETECTOR_FILE, detector.state_dict())
    tensors, rest = optimizer_to_files(optimizer.state_dict())
    write_tensors(building / "optimizer.safetensors", {**tensors, "__rng__": torch.get_rng_state()})
    write_json(
        building / "state.json", {"step": step, "optimizer": rest, "lines": lines, "grasp": config.to_dict()}
    )
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(building, folder)


def _load_resume(
    out: Path, detector: nn.Module, optimizer: torch.optim.Optimizer, config: KeyframeGraspConfig
) -> tuple[int, list[str]]:
    """The step and metrics lines to continue from (0, [] without a resumable state of this config)."""
    folder = out / RESUME
    if not (folder / "state.json").is_file():
        return 0, []
    state = read_json(folder / "state.json")
    if state["grasp"] != json.loads(json.dumps(config.to_dict())):
        raise ValueError(
            f"{folder}: an interrupted pretraining with other settings; remove it or use another --out"
        )
    detector.load_state_dict(read_tensors(folder / DETECTOR_FILE))
    tensors = read_tensors(folder / "optimizer.safetensors")
    torch.set_rng_state(tensors.pop("__rng__"))
    optimizer.load_state_dict(optimizer_from_files(tensors, state["optimizer"]))
    return int(state["step"]), list(state["lines"])


def _fit(
    detector: KeyframeGraspDetector,
    train_set: KeyframeDataset,
    config: KeyframeGraspConfig,
    show_progress: bool,
) -> list[str]:
    """``config.steps`` AdamW steps in the seeded batch order of the policies' trainer; resumes an
    interrupted run from ``out/resume`` (saved every ``checkpoint_every`` steps). The metrics lines."""
    device, out = next(detector.parameters()).device, Path(config.out)
    trainable = [p for p in detector.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(trainable, lr=config.lr, weight_decay=config.weight_decay)
    step, lines = _load_resume(out, detector, optimizer, config)
    sampler = StepBatchSampler(len(train_set), config.batch_size, seed=config.seed, start_step=step)
    progress = tqdm(
        total=config.steps, initial=step, desc="pretrain grasp", unit="step", disable=not show_progress
    )
    detector.train()
    loader = DataLoader(
        train_set, batch_sampler=sampler, generator=torch.Generator().manual_seed(config.seed)
    )
    for batch in loader:  # (its own generator: iterating must not draw from the global RNG)
        if step >= config.steps:
            break
        batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
        loss, values = detector(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        step += 1
        progress.update(1)
        progress.set_postfix(loss=f"{values['loss']:.3f}")
        if step % config.log_every == 0 or step == config.steps:
            lines.append(json.dumps({"step": step, **values}))
        if step % config.checkpoint_every == 0 and step < config.steps:
            _save_resume(out, detector, optimizer, step, lines, config)
    progress.close()
    return lines


def load_keyframe_detector(folder: str | os.PathLike | None) -> tuple[KeyframeGraspDetector, dict[str, Any]]:
    """A pretrained keyframe detector and its ``config.json``; one-line errors for a missing
    folder or an ALOHA detector."""
    if folder is None:
        raise ValueError(
            "gpa_* keyframe policies need a pretrained grasp detector: run `aloha-gpa pretrain-grasp "
            "--data DIR... --tasks all` and pass --grasp-checkpoint FOLDER"
        )
    folder = Path(folder)
    meta = read_json(folder / DETECTOR_CONFIG)
    if meta.get("kind") != KIND:
        raise CheckpointError(
            f"{folder / DETECTOR_CONFIG}: an ALOHA grasp detector; keyframe policies need one pretrained "
            "on Panda keyframe demos"
        )
    detector = KeyframeGraspDetector(KeyframeConfig.from_dict(meta["model"]))
    missing, unexpected = detector.load_state_dict(read_tensors(folder / DETECTOR_FILE), strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{folder / DETECTOR_FILE}: not a keyframe grasp detector (missing {missing[:3]}, "
            f"unexpected {unexpected[:3]})"
        )
    return detector.eval(), meta
