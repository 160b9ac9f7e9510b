"""Checkpoints as safetensors + JSON (never pickles), written atomically.

A checkpoint is a folder:

- ``model.safetensors``: the policy's state_dict (network, frozen grasp trunk, Normalizer);
- ``config.json``: the :class:`TrainConfig`, the recording it was trained on (data folder and
  the :class:`~aloha_gpa.envs.EnvConfig` it was recorded in), the step;
- ``optimizer.safetensors`` + ``trainer.json`` (resumable checkpoints only): the optimiser's
  tensors and the rest of its state, the schedule, the RNG states, the step and the best
  validation loss.

A run folder keeps ``checkpoints/step_NNNNNNN``, ``checkpoints/last`` and ``checkpoints/best``.
``training.loading.load_policy`` takes a run folder (``best``, else ``last``) or one checkpoint folder.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from aloha_gpa.data.chunk.recordings import Recording
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.files import write_json
from aloha_gpa.training.config import TrainConfig

MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
OPTIMIZER_FILE = "optimizer.safetensors"
TRAINER_FILE = "trainer.json"
FORMAT_VERSION = 2
"""2: the recording as an EnvConfig; 1 (read too): loose data fields and older setting names."""


class CheckpointError(ValueError):
    """A checkpoint folder that is missing, incomplete or unreadable; the message names the file."""


def read_json(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: file not found")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CheckpointError(f"{path}: not valid JSON ({error})") from None


def read_tensors(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise CheckpointError(f"{path}: file not found")
    try:
        return load_file(path)
    except (SafetensorError, OSError) as error:
        raise CheckpointError(f"{path}: not a readable safetensors file ({error})") from None


def write_tensors(path: Path, state: dict[str, torch.Tensor]) -> Path:
    """Save tensors (on any device, in any memory layout) to a safetensors file atomically."""
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file({key: value.detach().cpu().contiguous() for key, value in state.items()}, temporary)
    os.replace(temporary, path)
    return path


def optimizer_to_files(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split an optimiser state_dict into its tensors and a JSON-able rest."""
    tensors, per_parameter = {}, {}
    for index, values in state["state"].items():
        per_parameter[str(index)] = {}
        for name, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{index}.{name}"] = value
            else:
                per_parameter[str(index)][name] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": per_parameter}


def optimizer_from_files(tensors: dict[str, torch.Tensor], rest: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`optimizer_to_files`."""
    state: dict[int, dict[str, Any]] = {int(i): dict(v) for i, v in rest["scalars"].items()}
    for key, value in tensors.items():
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    return {"state": state, "param_groups": rest["param_groups"]}


@dataclass
class TrainerState:
    """What a resumable checkpoint holds besides the model."""

    step: int
    optimizer: dict[str, Any]
    scheduler: dict[str, Any]
    rng: torch.Tensor
    best_val_loss: float | None


def run_metadata(config: TrainConfig, recording: Any) -> dict[str, Any]:
    """What a run folder's and a checkpoint's ``config.json`` say about the run."""
    return {"format_version": FORMAT_VERSION, "train": config.to_dict(), "recording": recording.to_dict()}


def upgrade_metadata(meta: dict[str, Any]) -> dict[str, Any]:
    """Format-1 metadata (loose data fields, ``state_dim`` ...) in today's format; others unchanged."""
    if meta.get("format_version", 1) >= FORMAT_VERSION:
        return meta
    meta = copy.deepcopy(meta)
    train, data = meta["train"], meta.pop("data")
    act, inference = train["model"]["act"], train["model"]["inference"]
    act["state_size"], act["action_size"] = act.pop("state_dim"), act.pop("action_dim")
    inference["temporal_ensemble"] = inference.pop("temporal_ensemble_coeff")
    train["loader_workers"] = train.pop("num_workers")
    env = EnvConfig(
        data["task"],
        control_hz=data["control_hz"],
        cameras=tuple(data["cameras"]),
        image_size=tuple(data["image_size"]),
        physics=data["physics"],
        render=RenderConfig.fast() if data["fast_render"] else RenderConfig(shadow_size=None),
    )
    recording = Recording(Path(data["folder"]), env, data["episodes"])
    return {**meta, "format_version": FORMAT_VERSION, "recording": recording.to_dict()}


def save_checkpoint(
    folder: Path,
    policy: torch.nn.Module,
    config: TrainConfig,
    recording: Any,
    step: int,
    trainer: TrainerState | None = None,
) -> Path:
    """Write a checkpoint folder atomically: built beside it, then renamed into place."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    building = folder.with_name(f".{folder.name}.building")
    shutil.rmtree(building, ignore_errors=True)
    building.mkdir()
    write_tensors(building / MODEL_FILE, policy.state_dict())
    write_json(building / CONFIG_FILE, {**run_metadata(config, recording), "step": step})
    if trainer is not None:
        tensors, rest = optimizer_to_files(trainer.optimizer)
        write_tensors(building / OPTIMIZER_FILE, {**tensors, "__rng__": trainer.rng})
        payload = {
            "step": trainer.step,
            "optimizer": rest,
            "scheduler": trainer.scheduler,
            "best_val_loss": trainer.best_val_loss,
        }
        write_json(building / TRAINER_FILE, payload)
    old = folder.with_name(f".{folder.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if folder.exists():
        os.replace(folder, old)
    os.replace(building, folder)
    shutil.rmtree(old, ignore_errors=True)
    return folder


def load_trainer_state(folder: Path) -> TrainerState:
    """The optimiser / schedule / RNG state of a resumable checkpoint."""
    rest = read_json(folder / TRAINER_FILE)
    tensors = read_tensors(folder / OPTIMIZER_FILE)
    rng = tensors.pop("__rng__", None)
    if rng is None:
        raise CheckpointError(f"{folder / OPTIMIZER_FILE}: no RNG state (__rng__)")
    return TrainerState(
        step=int(rest["step"]),
        optimizer=optimizer_from_files(tensors, rest["optimizer"]),
        scheduler=rest["scheduler"],
        rng=rng,
        best_val_loss=rest["best_val_loss"],
    )


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """A checkpoint folder from a run folder (its ``best``, else ``last``) or a checkpoint folder."""
    path = Path(path)
    if (path / "checkpoints").is_dir():
        for name in ("best", "last"):
            if (path / "checkpoints" / name).is_dir():
                return path / "checkpoints" / name
        raise CheckpointError(f"{path}: the run has no best or last checkpoint yet")
    if (path / MODEL_FILE).exists() or (path / CONFIG_FILE).exists():
        return path
    if not path.exists():
        raise CheckpointError(f"{path}: no such run or checkpoint folder")
    raise CheckpointError(f"{path}: neither a checkpoint ({MODEL_FILE}) nor a run folder (checkpoints/)")


def read_metadata(path: Path, keys: tuple[str, ...] = ("train", "recording")) -> dict[str, Any]:
    """A run's or checkpoint's ``config.json``, in today's format; ``CheckpointError`` naming it."""
    meta = read_json(path)
    try:
        meta = upgrade_metadata(meta)
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: unreadable format-1 metadata ({error!r})") from None
    for key in keys:
        if key not in meta:
            raise CheckpointError(f"{path}: missing field {key!r}")
    return meta


def read_train_config(path: Path, meta: dict[str, Any]) -> TrainConfig:
    """The :class:`TrainConfig` of metadata read from ``path``."""
    try:
        return TrainConfig.from_dict(meta["train"])
    except (TypeError, KeyError, ValueError) as error:
        raise CheckpointError(f"{path}: invalid training configuration ({error})") from None
