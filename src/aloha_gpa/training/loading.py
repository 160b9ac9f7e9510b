"""``load_policy``: a trained policy of either family from a run or checkpoint folder."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from torch import nn

from aloha_gpa import precision
from aloha_gpa.training.checkpoint import (
    CONFIG_FILE,
    MODEL_FILE,
    CheckpointError,
    read_metadata,
    read_tensors,
    read_train_config,
    resolve_checkpoint,
)
from aloha_gpa.training.config import TrainConfig
from aloha_gpa.training.families import family_of


def _checkpoint_config(path: str | os.PathLike) -> tuple[Path, dict[str, Any], TrainConfig]:
    """A run's or checkpoint's folder, its metadata and its training configuration."""
    folder = resolve_checkpoint(path)
    meta = read_metadata(folder / CONFIG_FILE, ("train", "recording", "step"))
    return folder, meta, read_train_config(folder / CONFIG_FILE, meta)


def checkpoint_policy(path: str | os.PathLike) -> str:
    """The policy name a run or checkpoint folder holds, read from its config (nothing is loaded)."""
    return _checkpoint_config(path)[2].policy


def load_policy(
    path: str | os.PathLike,
    *,
    temporal_ensemble: float | None = None,
    bf16: bool | None = None,
    compile: bool = False,
) -> tuple[nn.Module, dict[str, Any]]:
    """The trained policy of a run or checkpoint folder, in eval mode, and its metadata.

    Args:
        path: run folder or checkpoint folder.
        temporal_ensemble: ACT's temporal-ensembling coefficient m (``None``: the action queue);
            chunk policies only.
        bf16: the inference precision (``None``: the run's where bf16 is native, else fp32).
        compile: predict chunks with the network compiled by ``torch.compile``
            (``InferenceConfig.compile``); chunk policies only.

    Returns:
        (policy, info) where ``info`` holds ``family`` (``chunk`` or ``keyframe``), ``env`` (the
        :class:`~aloha_gpa.envs.EnvConfig` the training data was recorded in), ``cameras`` and
        ``input_size`` (a chunk policy's frames), ``data`` (the data folder(s)), ``policy``, ``step``
        and ``checkpoint``; a keyframe policy's also ``tasks``.
    """
    folder, meta, config = _checkpoint_config(path)
    family = family_of(config)
    bf16 = False if bf16 is None and not precision.native_bf16() else bf16  # emulated: slow
    if config.is_keyframe:
        if temporal_ensemble is not None:
            raise ValueError(f"temporal_ensemble: {config.policy!r} predicts keyframes, not action chunks")
        if compile:
            raise ValueError(f"compile: applies to chunk policies; {config.policy!r} predicts keyframes")
        config.bf16 = config.bf16 if bf16 is None else bf16
    else:
        inference = config.model.inference
        config.model.inference = dataclasses.replace(
            inference,
            temporal_ensemble=temporal_ensemble,
            bf16=inference.bf16 if bf16 is None else bf16,
            compile=compile,
        )
    policy = family.rebuild(config)
    missing, unexpected = policy.load_state_dict(read_tensors(folder / MODEL_FILE), strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{folder / MODEL_FILE}: does not match a {config.policy!r} policy "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    recording = family.recording_from_dict(meta["recording"])
    info = {
        "family": family.name,
        **family.info(config, recording),
        "policy": config.policy,
        "step": meta["step"],
        "checkpoint": str(folder),
    }
    return policy.eval(), info
