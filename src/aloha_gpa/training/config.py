"""Training settings: ``TrainConfig``, ``GraspConfig`` and the ``paper`` / ``cpu`` / ``smoke`` presets.

A preset fills every field; explicit overrides (CLI flags) win. Configurations round-trip
through JSON (``to_dict`` / ``from_dict``) so a run folder says exactly how it was trained.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from aloha_gpa.data.recordings import read_recording
from aloha_gpa.models import POLICY_NAMES, ACTConfig, InferenceConfig, PolicyConfig

PRESETS = ("paper", "cpu", "smoke")
"""``paper``: ACT's hyper-parameters at 480x640, for a GPU. ``cpu``: a smaller model on 120x160
images under bf16, about an hour on two cores. ``smoke``: a few seconds, for tests and the demo."""
SCHEDULES = ("constant", "cosine")

_MODELS = {
    "paper": {"d_model": 512, "n_heads": 8, "dim_feedforward": 3200, "n_encoder_layers": 4,
              "n_vae_encoder_layers": 4, "chunk_size": 100},
    "cpu": {"d_model": 256, "n_heads": 8, "dim_feedforward": 1024, "n_encoder_layers": 4,
            "n_vae_encoder_layers": 2, "chunk_size": 50},
    "smoke": {"d_model": 32, "n_heads": 2, "dim_feedforward": 64, "n_encoder_layers": 1,
              "n_vae_encoder_layers": 1, "chunk_size": 10},
}  # fmt: skip
_TRAINING = {
    "paper": {"steps": 100_000, "batch_size": 8, "lr": 1e-5, "lr_backbone": 1e-5, "schedule": "constant",
              "warmup_steps": 0, "image_size": (480, 640), "bf16": False, "val_every": 2000,
              "checkpoint_every": 10_000, "log_every": 50, "loader_workers": 4, "val_batches": 50},
    "cpu": {"steps": 15_000, "batch_size": 8, "lr": 1e-4, "lr_backbone": 1e-4, "schedule": "cosine",
            "warmup_steps": 200, "image_size": (120, 160), "bf16": True, "val_every": 1000,
            "checkpoint_every": 2500, "log_every": 25, "loader_workers": 0, "val_batches": 25},
    "smoke": {"steps": 20, "batch_size": 2, "lr": 1e-4, "lr_backbone": 1e-4, "schedule": "constant",
              "warmup_steps": 0, "image_size": (60, 80), "bf16": False, "val_every": 10,
              "checkpoint_every": 10, "log_every": 5, "loader_workers": 0, "val_batches": 2},
}  # fmt: skip
_GRASP = {
    "paper": {"steps": 20_000, "batch_size": 16, "lr": 1e-4, "image_size": (480, 640), "bf16": False},
    "cpu": {"steps": 1500, "batch_size": 16, "lr": 3e-4, "image_size": (120, 160), "bf16": True},
    "smoke": {"steps": 10, "batch_size": 2, "lr": 1e-4, "image_size": (60, 80), "bf16": False},
}


def _check_preset(preset: str) -> None:
    if preset not in PRESETS:
        raise ValueError(f"preset: unknown preset {preset!r}; allowed: {list(PRESETS)}")


def _positive(config: Any, names: tuple[str, ...]) -> None:
    bad = {name: getattr(config, name) for name in names if getattr(config, name) <= 0}
    if bad:
        raise ValueError(f"{type(config).__name__}: expected positive values, got {bad}")


@dataclass
class TrainConfig:
    """One policy training run.

    Attributes:
        policy: one of ``act``, ``ram``, ``gpa_act``, ``gpa_ram``.
        data: folder of recorded episodes (with the ``manifest.json`` of ``aloha-gpa generate``).
        out: the run folder (checkpoints, metrics, plots).
        model: the policy's architecture and inference settings.
        preset: the preset the other values came from (kept for the record).
        steps: optimiser steps in total (a resumed run continues up to this number).
        batch_size: items per step and process.
        lr, lr_backbone: AdamW learning rates of the network and of its ResNet trunk.
        weight_decay: AdamW weight decay (not applied to norms, biases or SSM A / D).
        grad_clip: max global gradient norm.
        schedule: ``constant`` or ``cosine`` (to 0 at ``steps``), after ``warmup_steps`` linear warm-up.
        image_size: (h, w) frames are resized to; the policy sees this size at evaluation too.
        val_fraction: share of episodes held out for the validation loss.
        val_every, val_batches: validation period (steps) and how many fixed batches it averages.
        checkpoint_every, log_every: periods in steps.
        seed: seeds the split, the model, the sampler and dropout.
        bf16: bf16 autocast for the forward pass (the scan and the loss stay fp32).
        loader_workers: DataLoader worker processes.
        grasp_checkpoint: pretrained detector folder (``gpa_*`` only).
    """

    policy: str
    data: str
    out: str
    model: PolicyConfig
    preset: str = "cpu"
    steps: int = 15_000
    batch_size: int = 8
    lr: float = 1e-4
    lr_backbone: float = 1e-4
    weight_decay: float = 1e-4
    grad_clip: float = 10.0
    schedule: str = "cosine"
    warmup_steps: int = 200
    image_size: tuple[int, int] = (120, 160)
    val_fraction: float = 0.1
    val_every: int = 1000
    val_batches: int = 25
    checkpoint_every: int = 2500
    log_every: int = 25
    seed: int = 0
    bf16: bool = True
    loader_workers: int = 0
    grasp_checkpoint: str | None = None

    def __post_init__(self) -> None:
        if self.policy not in POLICY_NAMES:
            raise ValueError(f"policy: unknown name {self.policy!r}; allowed: {list(POLICY_NAMES)}")
        _check_preset(self.preset)
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule: {self.schedule!r}; allowed: {list(SCHEDULES)}")
        _positive(self, ("steps", "batch_size", "lr", "lr_backbone", "val_every", "val_batches"))
        _positive(self, ("checkpoint_every", "log_every", "grad_clip"))
        if self.warmup_steps < 0 or self.loader_workers < 0 or self.weight_decay < 0:
            raise ValueError(
                f"TrainConfig: expected warmup_steps, loader_workers, weight_decay >= 0, got "
                f"{self.warmup_steps}, {self.loader_workers}, {self.weight_decay}"
            )
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction: expected a value in (0, 1), got {self.val_fraction}")
        self.image_size = tuple(self.image_size)
        if len(self.image_size) != 2 or min(self.image_size) < 32:
            raise ValueError(
                f"image_size: expected (height, width) of at least 32 each, got {self.image_size}"
            )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        values = dict(values)
        values["model"] = policy_config_from_dict(values["model"])
        return cls(**values)


@dataclass
class GraspConfig:
    """Pretraining of the grasp-pose detector (``aloha-gpa pretrain-grasp``)."""

    data: str
    out: str
    preset: str = "cpu"
    steps: int = 1500
    batch_size: int = 16
    lr: float = 3e-4
    weight_decay: float = 1e-4
    image_size: tuple[int, int] = (120, 160)
    val_fraction: float = 0.1
    seed: int = 0
    bf16: bool = True
    log_every: int = 25

    def __post_init__(self) -> None:
        _check_preset(self.preset)
        _positive(self, ("steps", "batch_size", "lr", "log_every"))
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction: expected a value in (0, 1), got {self.val_fraction}")
        self.image_size = tuple(self.image_size)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def policy_config_from_dict(values: dict[str, Any]) -> PolicyConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`PolicyConfig`."""
    values = dict(values)
    act = dict(values.pop("act"))
    act["cameras"] = tuple(act["cameras"])
    return PolicyConfig(act=ACTConfig(**act), inference=InferenceConfig(**values.pop("inference")), **values)


def preset_training(preset: str) -> dict[str, Any]:
    """The training settings of ``preset`` (steps, batch size, image size, ...), a fresh copy."""
    _check_preset(preset)
    return dict(_TRAINING[preset])


def preset_model(preset: str, cameras: tuple[str, ...], state_size: int, action_size: int) -> ACTConfig:
    """The ACT hyper-parameters of ``preset`` for ``cameras`` and the data's state / action sizes."""
    _check_preset(preset)
    return ACTConfig(
        state_size=state_size, action_size=action_size, cameras=tuple(cameras), **_MODELS[preset]
    )


def make_train_config(
    policy: str,
    data: str,
    out: str,
    *,
    preset: str = "cpu",
    cameras: tuple[str, ...] = ("top",),
    model_overrides: dict[str, Any] | None = None,
    **overrides: Any,
) -> TrainConfig:
    """A :class:`TrainConfig` from ``preset`` with ``overrides`` (fields of TrainConfig) and
    ``model_overrides`` (fields of ACTConfig, or ``ram_*`` / ``fusion_layers`` of PolicyConfig).

    The state and action sizes are those of the environment ``data`` was recorded in."""
    env = read_recording(data).env
    act_fields = {f.name for f in dataclasses.fields(ACTConfig)}
    act_values = {k: v for k, v in (model_overrides or {}).items() if k in act_fields}
    policy_values = {k: v for k, v in (model_overrides or {}).items() if k not in act_fields}
    act = preset_model(preset, cameras, env.state_size, env.action_size)
    act = dataclasses.replace(act, **act_values)
    training = {**_TRAINING[preset], **{k: v for k, v in overrides.items() if v is not None}}
    model = PolicyConfig(act=act, inference=InferenceConfig(bf16=training["bf16"]), **policy_values)
    return TrainConfig(policy=policy, data=str(data), out=str(out), preset=preset, model=model, **training)


def make_grasp_config(data: str, out: str, *, preset: str = "cpu", **overrides: Any) -> GraspConfig:
    """A :class:`GraspConfig` from ``preset`` with the non-None ``overrides``."""
    _check_preset(preset)
    values = {**_GRASP[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return GraspConfig(data=str(data), out=str(out), preset=preset, **values)
