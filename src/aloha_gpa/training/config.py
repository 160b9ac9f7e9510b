"""Training settings: ``TrainConfig``, ``GraspConfig`` and the ``paper`` / ``cpu`` / ``smoke`` presets.

A preset fills every field; explicit overrides (CLI flags) win. Configurations round-trip
through JSON (``to_dict`` / ``from_dict``) so a run folder says exactly how it was trained.
Two policy families share ``TrainConfig``: the chunk policies of ALOHA (``model`` a
``PolicyConfig``, ``data`` one folder) and the keyframe policies of the Panda suite (``model`` a
``KeyframeConfig``, ``data`` task folders or their parent, ``tasks`` the tasks trained on).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from aloha_gpa.data.chunk.recordings import read_recording
from aloha_gpa.data.keyframe.recording import read_keyframe_recording
from aloha_gpa.models import POLICY_NAMES, ACTConfig, InferenceConfig, PolicyConfig
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES, keyframe_config
from aloha_gpa.precision import NATIVE, resolve_bf16

PRESETS = ("paper", "cpu", "smoke")
"""``paper``: ACT's hyper-parameters at 480x640, for a GPU. ``cpu``: a smaller model on 120x160
images (bf16 where the machine computes it natively, see ``aloha_gpa.precision``), about an
hour on two cores. ``smoke``: a few seconds, for tests and the demo."""
SCHEDULES = ("constant", "cosine")
ALL_POLICY_NAMES = (*POLICY_NAMES, *KEYFRAME_POLICY_NAMES)
DEFAULT_INPUT_SIZE = (120, 160)
"""What a chunk policy sees unless told otherwise: the ``cpu`` preset's frames."""
"""The chunk policies (ALOHA) and the keyframe policies (Panda)."""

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
              "warmup_steps": 0, "input_size": (480, 640), "bf16": False, "val_every": 2000,
              "checkpoint_every": 10_000, "log_every": 50, "loader_workers": 4, "val_batches": 50},
    "cpu": {"steps": 15_000, "batch_size": 8, "lr": 1e-4, "lr_backbone": 1e-4, "schedule": "cosine",
            "warmup_steps": 200, "input_size": (120, 160), "bf16": NATIVE, "val_every": 1000,
            "checkpoint_every": 2500, "log_every": 25, "loader_workers": 0, "val_batches": 25},
    "smoke": {"steps": 20, "batch_size": 2, "lr": 1e-4, "lr_backbone": 1e-4, "schedule": "constant",
              "warmup_steps": 0, "input_size": (60, 80), "bf16": False, "val_every": 10,
              "checkpoint_every": 10, "log_every": 5, "loader_workers": 0, "val_batches": 2},
}  # fmt: skip
_GRASP = {
    "paper": {"steps": 20_000, "batch_size": 16, "lr": 1e-4, "input_size": (480, 640), "bf16": False},
    "cpu": {"steps": 1500, "batch_size": 16, "lr": 3e-4, "input_size": (120, 160), "bf16": NATIVE},
    "smoke": {"steps": 10, "batch_size": 2, "lr": 1e-4, "input_size": (60, 80), "bf16": False},
}


_KEYFRAME_MODELS = {
    "paper": {"resolution": 224, "patch_size": 14, "im_channels": 64, "d_model": 512, "n_heads": 8,
              "depth": 8, "dim_feedforward": 2048, "language_width": 512, "max_tokens": 77,
              "max_points": 65536},
    "cpu": {"resolution": 64, "patch_size": 8, "im_channels": 32, "d_model": 128, "n_heads": 4,
            "depth": 4, "dim_feedforward": 512, "language_width": 64, "max_tokens": 16,
            "max_points": 8192, "mixer": "mamba2"},
    "smoke": {"resolution": 16, "patch_size": 4, "im_channels": 8, "d_model": 16, "n_heads": 2,
              "depth": 2, "dim_feedforward": 32, "language_width": 16, "max_tokens": 8,
              "max_points": 512},
}  # fmt: skip
_KEYFRAME_TRAINING = {
    "paper": {"steps": 80_000, "batch_size": 24, "lr": 1e-4, "schedule": "cosine", "warmup_steps": 2000,
              "bf16": False, "val_every": 2000, "checkpoint_every": 10_000, "log_every": 50,
              "loader_workers": 4, "val_batches": 50},
    "cpu": {"steps": 6000, "batch_size": 8, "lr": 3e-4, "schedule": "cosine", "warmup_steps": 300,
            "bf16": NATIVE, "val_every": 500, "checkpoint_every": 1000, "log_every": 25,
            "loader_workers": 0, "val_batches": 10},
    "smoke": {"steps": 4, "batch_size": 2, "lr": 1e-3, "schedule": "constant", "warmup_steps": 0,
              "bf16": False, "val_every": 2, "checkpoint_every": 2, "log_every": 1,
              "loader_workers": 0, "val_batches": 1},
}  # fmt: skip
"""Keyframe presets. ``paper``: RVT-2's sizes (224 px, d 512, 8 layers) and its 80 K steps, with
AdamW instead of LAMB (lr for batch 24); ``cpu``: 64 px views and d 128, about 2 hours for the
eight tasks on two cores (README); ``smoke``: seconds."""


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
        policy: one of ``act``, ``ram``, ``gpa_act``, ``gpa_ram`` (chunk policies, ALOHA) or
            ``rvt2``, ``c2f_ram`` (keyframes, Panda).
        data: folder of recorded episodes (with the ``manifest.json`` of ``aloha-gpa generate``);
            keyframe policies: a tuple of task folders or parents of task folders.
        out: the run folder (checkpoints, metrics, plots).
        model: the policy's architecture and inference settings (``PolicyConfig`` or
            ``KeyframeConfig``).
        preset: the preset the other values came from (kept for the record).
        steps: optimiser steps in total (a resumed run continues up to this number).
        batch_size: items per step and process.
        lr, lr_backbone: AdamW learning rates of the network and of its ResNet trunk.
        weight_decay: AdamW weight decay (not applied to norms, biases or SSM A / D).
        grad_clip: max global gradient norm.
        schedule: ``constant`` or ``cosine`` (to 0 at ``steps``), after ``warmup_steps`` linear warm-up.
        input_size: (h, w) a chunk policy's frames are resized to, in training and at evaluation
            (the recording's render size is its ``EnvConfig.image_size``); ``None`` for keyframe
            policies, which see point clouds rendered into virtual views (chunk default
            :data:`DEFAULT_INPUT_SIZE`).
        val_fraction: share of episodes held out for the validation loss.
        val_every, val_batches: validation period (steps) and how many fixed batches it averages.
        checkpoint_every, log_every: periods in steps.
        seed: seeds the split, the model, the sampler and dropout.
        bf16: bf16 autocast for the forward pass (the scan and the loss stay fp32); ``"native"``
            (the default) becomes ``True`` where the hardware computes bf16, else ``False``.
        loader_workers: DataLoader worker processes.
        grasp_checkpoint: pretrained detector folder (``gpa_*`` only).
        tasks: the tasks trained on (keyframe policies; ``None``: every task in ``data``).
    """

    policy: str
    data: str | tuple[str, ...]
    out: str
    model: PolicyConfig | KeyframeConfig
    preset: str = "cpu"
    steps: int = 15_000
    batch_size: int = 8
    lr: float = 1e-4
    lr_backbone: float = 1e-4
    weight_decay: float = 1e-4
    grad_clip: float = 10.0
    schedule: str = "cosine"
    warmup_steps: int = 200
    input_size: tuple[int, int] | None = None
    val_fraction: float = 0.1
    val_every: int = 1000
    val_batches: int = 25
    checkpoint_every: int = 2500
    log_every: int = 25
    seed: int = 0
    bf16: bool | str = NATIVE
    loader_workers: int = 0
    grasp_checkpoint: str | None = None
    tasks: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        self.bf16 = resolve_bf16(self.bf16)
        if self.policy not in ALL_POLICY_NAMES:
            raise ValueError(f"policy: unknown name {self.policy!r}; allowed: {list(ALL_POLICY_NAMES)}")
        expected = KeyframeConfig if self.is_keyframe else PolicyConfig
        if not isinstance(self.model, expected):
            raise ValueError(f"model: policy {self.policy!r} needs a {expected.__name__}")
        if self.is_keyframe:
            self.data = tuple(
                str(folder) for folder in ([self.data] if isinstance(self.data, str) else self.data)
            )
            self.tasks = tuple(self.tasks) if self.tasks is not None else None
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
        if self.is_keyframe:
            if self.input_size is not None:
                raise ValueError(f"input_size: a keyframe policy reads no images, got {self.input_size}")
            return
        self.input_size = tuple(self.input_size or DEFAULT_INPUT_SIZE)
        if len(self.input_size) != 2 or min(self.input_size) < 32:
            raise ValueError(
                f"input_size: expected (height, width) of at least 32 each, got {self.input_size}"
            )

    @property
    def is_keyframe(self) -> bool:
        """Whether the policy predicts keyframes (Panda) rather than action chunks (ALOHA)."""
        return self.policy in KEYFRAME_POLICY_NAMES

    def set_bf16(self, bf16: bool) -> None:
        """Train under bf16 (or fp32); a chunk policy also infers so (its ``InferenceConfig``)."""
        self.bf16 = bf16
        if not self.is_keyframe:
            self.model.inference.bf16 = bf16

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; runs saved before ``input_size`` had its name read too."""
        values = dict(values)
        if "image_size" in values:  # the earlier name (a keyframe run copied its render size there)
            legacy = values.pop("image_size")
            values.setdefault("input_size", None if values["policy"] in KEYFRAME_POLICY_NAMES else legacy)
        if values["policy"] in KEYFRAME_POLICY_NAMES:
            values["model"] = KeyframeConfig.from_dict(values["model"])
        else:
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
    input_size: tuple[int, int] = (120, 160)
    val_fraction: float = 0.1
    seed: int = 0
    bf16: bool | str = NATIVE
    log_every: int = 25

    def __post_init__(self) -> None:
        _check_preset(self.preset)
        self.bf16 = resolve_bf16(self.bf16)
        _positive(self, ("steps", "batch_size", "lr", "log_every"))
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction: expected a value in (0, 1), got {self.val_fraction}")
        self.input_size = tuple(self.input_size)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def policy_config_from_dict(values: dict[str, Any]) -> PolicyConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`PolicyConfig`."""
    values = dict(values)
    act = dict(values.pop("act"))
    act["cameras"] = tuple(act["cameras"])
    return PolicyConfig(act=ACTConfig(**act), inference=InferenceConfig(**values.pop("inference")), **values)


def preset_training(preset: str) -> dict[str, Any]:
    """The training settings of ``preset`` (steps, batch size, input size, ...), a fresh copy."""
    _check_preset(preset)
    return dict(_TRAINING[preset])


def preset_keyframe_model(preset: str) -> dict[str, Any]:
    """The keyframe policies' sizes of ``preset`` (resolution, widths, depth, points), a fresh copy."""
    _check_preset(preset)
    return dict(_KEYFRAME_MODELS[preset])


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
    training["bf16"] = resolve_bf16(training["bf16"])
    model = PolicyConfig(act=act, inference=InferenceConfig(bf16=training["bf16"]), **policy_values)
    return TrainConfig(policy=policy, data=str(data), out=str(out), preset=preset, model=model, **training)


def make_grasp_config(data: str, out: str, *, preset: str = "cpu", **overrides: Any) -> GraspConfig:
    """A :class:`GraspConfig` from ``preset`` with the non-None ``overrides``."""
    _check_preset(preset)
    values = {**_GRASP[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return GraspConfig(data=str(data), out=str(out), preset=preset, **values)


def make_keyframe_train_config(
    policy: str,
    data: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    tasks: Sequence[str] | None = None,
    preset: str = "cpu",
    model_overrides: dict[str, Any] | None = None,
    **overrides: Any,
) -> TrainConfig:
    """A keyframe policy's :class:`TrainConfig` from ``preset``, ``overrides`` (fields of
    TrainConfig) and ``model_overrides`` (fields of KeyframeConfig).

    The cameras are the recording's; ``tasks`` restricts the tasks found in ``data``."""
    _check_preset(preset)
    recording = read_keyframe_recording(data, tasks)
    model_values = {
        "cameras": recording.env.cameras,
        **preset_keyframe_model(preset),
        **(model_overrides or {}),
    }
    model = keyframe_config(policy, **model_values)
    training = {**_KEYFRAME_TRAINING[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return TrainConfig(
        policy=policy,
        data=tuple(str(folder) for folder in data),
        out=str(out),
        preset=preset,
        model=model,
        tasks=recording.tasks,
        lr_backbone=training["lr"],
        **training,
    )
