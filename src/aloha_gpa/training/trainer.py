"""``train``: one policy on its data, resumable, single-process or DDP under ``torchrun``.

Both policy families train here (``training.families``: chunk policies on an ALOHA
folder, keyframe policies on Panda task folders); the family supplies datasets and the policy.

The run folder holds ``config.json`` (what was asked), ``metrics.jsonl`` (one line per logged
step and per validation), ``loss_curve.png`` and ``checkpoints/`` (``step_NNNNNNN``, ``last``,
``best`` by validation loss). A resumed run restores model, optimiser, schedule, the torch RNG and
the step, and the batch order depends only on the step (``StepBatchSampler``), so it continues the
loss curve of an uninterrupted run exactly (single process; under DDP each rank's dropout RNG
restarts from the seed).
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from aloha_gpa.files import write_json
from aloha_gpa.training.checkpoint import (
    CheckpointError,
    TrainerState,
    load_trainer_state,
    read_metadata,
    read_tensors,
    read_train_config,
    run_metadata,
    save_checkpoint,
)
from aloha_gpa.training.config import TrainConfig
from aloha_gpa.training.data import StepBatchSampler
from aloha_gpa.training.families import family_of
from aloha_gpa.training.plots import plot_loss_curves

RUN_CONFIG = "config.json"
METRICS = "metrics.jsonl"


@dataclass
class TrainSummary:
    """Where a run ended and how it went; ``policy`` is the trained policy (in train mode)."""

    run: Path
    policy: nn.Module
    step: int
    train_loss: float
    best_val_loss: float | None
    seconds: float
    seconds_per_step: float
    stopped: bool = False  # by SIGTERM before ``steps``; ``checkpoints/last`` holds ``step``


@dataclass
class _Distributed:
    rank: int = 0
    world_size: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup_distributed() -> _Distributed:
    """Join the process group that ``torchrun`` describes in the environment (if any)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    cuda = torch.cuda.is_available()
    if world_size == 1:
        return _Distributed(device=torch.device("cuda" if cuda else "cpu"))
    if not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    rank = dist.get_rank()
    if cuda:
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local_rank)
        return _Distributed(rank, world_size, torch.device("cuda", local_rank))
    return _Distributed(rank, world_size)


def _decays(name: str, parameter: nn.Parameter) -> bool:
    """Weight decay only on weight matrices / kernels, not on norms, biases or SSM A and D."""
    return parameter.dim() >= 2 and not getattr(parameter, "_no_weight_decay", False) and "norm" not in name


def make_optimizer(policy: nn.Module, config: TrainConfig) -> torch.optim.AdamW:
    """AdamW with the ResNet trunk at ``lr_backbone`` and weight decay on matrices only."""
    groups: dict[tuple[bool, bool], list[nn.Parameter]] = {}
    for name, parameter in policy.network.named_parameters():
        if not parameter.requires_grad:
            continue  # the frozen grasp trunk
        backbone = name.startswith("tokenizer.trunk.")
        groups.setdefault((backbone, _decays(name, parameter)), []).append(parameter)
    return torch.optim.AdamW(
        [
            {
                "params": params,
                "lr": config.lr_backbone if backbone else config.lr,
                "weight_decay": config.weight_decay if decay else 0.0,
                "name": f"{'backbone' if backbone else 'network'}{'' if decay else '_no_decay'}",
            }
            for (backbone, decay), params in sorted(groups.items())
        ]
    )


def make_schedule(optimizer: torch.optim.Optimizer, config: TrainConfig) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up, then constant or cosine decay to zero at ``config.steps``."""
    warmup, total, cosine = config.warmup_steps, config.steps, config.schedule == "cosine"

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        if not cosine:
            return 1.0
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def _to(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """Tensors moved to ``device``; other entries (a keyframe batch's descriptions) as they are."""
    return {
        key: value.to(device, non_blocking=True) if isinstance(value, torch.Tensor) else value
        for key, value in batch.items()
    }


def _validation_batches(dataset: Dataset, config: TrainConfig) -> DataLoader:
    """A fixed, evenly spread subset of the validation items."""
    count = min(len(dataset), config.val_batches * config.batch_size)
    items = np.linspace(0, len(dataset) - 1, count).round().astype(int).tolist()
    return DataLoader(Subset(dataset, items), batch_size=config.batch_size, shuffle=False)


@torch.no_grad()
def validation_loss(policy: nn.Module, loader: DataLoader, device: torch.device, seed: int) -> float:
    """Mean loss over the fixed validation batches, with its own RNG (training's is untouched)."""
    was_training = policy.training
    policy.eval()
    losses = []
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(seed)
        for batch in loader:
            loss, _ = policy(_to(batch, device))
            losses.append(float(loss))
    policy.train(was_training)
    return float(np.mean(losses))


class _Metrics:
    """Appends JSON lines to ``metrics.jsonl``; on resume, drops lines past the resumed step."""

    def __init__(self, path: Path, resume_step: int | None) -> None:
        self.path = path
        if resume_step is not None and path.exists():
            kept = [line for line in path.read_text().splitlines() if json.loads(line)["step"] <= resume_step]
            temporary = path.with_name(f".{path.name}.tmp")
            temporary.write_text("".join(line + "\n" for line in kept))
            os.replace(temporary, path)
        elif resume_step is None:
            path.write_text("")

    def write(self, record: dict[str, Any]) -> None:
        with self.path.open("a") as file:
            file.write(json.dumps(record) + "\n")


@dataclass
class _Run:
    """Everything a training run holds while it trains (see :func:`train`)."""

    config: TrainConfig
    recording: Any  # the family's data description (Recording / KeyframeRecording)
    dist: _Distributed
    folder: Path
    policy: nn.Module
    model: nn.Module  # the policy, or its DDP wrapper
    optimizer: torch.optim.Optimizer
    schedule: torch.optim.lr_scheduler.LambdaLR
    loader: DataLoader
    val_loader: DataLoader
    metrics: _Metrics | None
    step: int = 0
    best_val: float | None = None


def train(config: TrainConfig, *, resume: bool = False, show_progress: bool = True) -> TrainSummary:
    """Train ``config.policy`` on ``config.data`` into the run folder ``config.out``.

    With ``resume=True`` the run continues from ``checkpoints/last`` of ``config.out``; pass the
    run's own configuration (:func:`load_run_config`), with ``steps`` raised to extend it.
    """
    started = time.perf_counter()
    run = _set_up(config, resume)
    first_step = run.step
    progress = tqdm(
        total=config.steps,
        initial=run.step,
        desc=f"train {config.policy}",
        unit="step",
        disable=not (show_progress and run.dist.main),
    )
    run.policy.train()
    loop_started = time.perf_counter()
    stop = _StopOnSigterm(enabled=run.dist.world_size == 1)
    with stop:
        loss = _loop(run, progress, stop, started)
    progress.close()
    seconds = time.perf_counter() - loop_started
    if run.dist.world_size > 1:
        dist.barrier()
    return TrainSummary(
        run=run.folder,
        policy=run.policy,
        step=run.step,
        train_loss=loss,
        best_val_loss=run.best_val,
        seconds=time.perf_counter() - started,
        seconds_per_step=seconds / max(1, run.step - first_step),
        stopped=stop.requested,
    )


class _StopOnSigterm:
    """SIGTERM (a scheduler's or a session's end) as a request to stop after the current step:
    the loop then saves ``checkpoints/last`` and returns, so a resume loses nothing. Single-process
    runs only (DDP ranks would see it at different steps); elsewhere SIGTERM keeps its default."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.requested = False
        self._previous: Any = None

    def _request(self, signum: int, frame: Any) -> None:
        self.requested = True

    def __enter__(self) -> _StopOnSigterm:
        if self.enabled:
            self._previous = signal.signal(signal.SIGTERM, self._request)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.enabled:
            signal.signal(signal.SIGTERM, self._previous)


def _loop(run: _Run, progress: tqdm, stop: _StopOnSigterm, started: float) -> float:
    """Steps until ``config.steps`` or a stop request; returns the last training loss."""
    config, loss = run.config, float("nan")
    for batch in run.loader:
        values = _optimizer_step(run, batch)
        loss = values["loss"]
        if run.metrics is not None and (run.step % config.log_every == 0 or run.step == config.steps):
            run.metrics.write({"step": run.step, **values, "time_s": time.perf_counter() - started})
        if run.step % config.val_every == 0 or run.step == config.steps:
            _validate(run)
        if run.dist.main and (run.step % config.checkpoint_every == 0 or run.step == config.steps):
            _save_progress(run)
        progress.update(1)
        best = f"{run.best_val:.3f}" if run.best_val is not None else "-"
        progress.set_postfix(loss=f"{loss:.3f}", val=best)
        if run.step >= config.steps:
            break
        if stop.requested:
            if run.dist.main:
                _save_progress(run)
            break
    return loss


def _recording(config: TrainConfig, resume: bool) -> Any:
    """The data's description (its family's); checks that the run folder fits the request."""
    folder, family = Path(config.out), family_of(config)
    if resume:
        path = check_resumable(folder) / RUN_CONFIG
        return family.recording_from_dict(read_metadata(path)["recording"])
    if (folder / "checkpoints").exists():
        raise ValueError(
            f"{folder}: already holds a training run; pass --resume {folder} or choose another --out"
        )
    return family.read_recording(config)


def _set_up(config: TrainConfig, resume: bool) -> _Run:
    """Data, policy, optimiser and schedule (restored when resuming), loaders and metrics file."""
    recording = _recording(config, resume)
    env = _setup_distributed()
    folder, family = Path(config.out), family_of(config)
    data = family.datasets(config, recording)
    train_set, val_set = data.train, data.val
    torch.manual_seed(config.seed)
    policy = family.build(config, data).to(env.device)
    optimizer = make_optimizer(policy, config)
    schedule = make_schedule(optimizer, config)
    step, best_val = _restore(folder, policy, optimizer, schedule) if resume else (0, None)
    if step >= config.steps:
        raise ValueError(f"steps: the run is already at step {step}; pass a larger --steps to continue")
    model: nn.Module = policy
    if env.world_size > 1:
        torch.manual_seed(config.seed + 1000 * env.rank + step)  # each rank its own dropout noise
        model = DistributedDataParallel(
            policy, device_ids=[env.device.index] if env.device.type == "cuda" else None
        )
    metrics = None
    if env.main:
        folder.mkdir(parents=True, exist_ok=True)
        write_json(folder / RUN_CONFIG, run_metadata(config, recording))
        metrics = _Metrics(folder / METRICS, step if resume else None)
    sampler = StepBatchSampler(
        len(train_set), config.batch_size, seed=config.seed, start_step=step, rank=env.rank,
        world_size=env.world_size,
    )  # fmt: skip
    loader = DataLoader(
        train_set,
        batch_sampler=sampler,
        num_workers=config.loader_workers,
        generator=torch.Generator().manual_seed(config.seed),
        pin_memory=env.device.type == "cuda",
    )
    val_loader = _validation_batches(val_set, config)
    return _Run(
        config,
        recording,
        env,
        folder,
        policy,
        model,
        optimizer,
        schedule,
        loader,
        val_loader,
        metrics,
        step,
        best_val,
    )


def _restore(
    folder: Path,
    policy: nn.Module,
    optimizer: torch.optim.Optimizer,
    schedule: torch.optim.lr_scheduler.LambdaLR,
) -> tuple[int, float | None]:
    """Model, optimiser, schedule and torch RNG from ``checkpoints/last``; returns (step, best val)."""
    last = folder / "checkpoints" / "last"
    policy.load_state_dict(read_tensors(last / "model.safetensors"))
    state = load_trainer_state(last)
    optimizer.load_state_dict(state.optimizer)
    schedule.load_state_dict(state.scheduler)
    torch.set_rng_state(state.rng)
    return state.step, state.best_val_loss


def _optimizer_step(run: _Run, batch: dict[str, torch.Tensor]) -> dict[str, float]:
    """One step on ``batch``; returns the loss terms, the gradient norm and the learning rate."""
    loss, values = run.model(_to(batch, run.dist.device))
    run.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    grad_norm = float(nn.utils.clip_grad_norm_(run.policy.parameters(), run.config.grad_clip))
    run.optimizer.step()
    run.schedule.step()
    run.step += 1
    return {**values, "grad_norm": grad_norm, "lr": run.optimizer.param_groups[-1]["lr"]}


def _validate(run: _Run) -> None:
    """Validation loss; a new best is saved as ``checkpoints/best``."""
    val = validation_loss(run.policy, run.val_loader, run.dist.device, run.config.seed)
    if run.metrics is not None:
        run.metrics.write({"step": run.step, "val_loss": val})
    if run.dist.main and (run.best_val is None or val < run.best_val):
        run.best_val = val
        _checkpoint(run, "best", resumable=False)


def _save_progress(run: _Run) -> None:
    """``step_N`` (every ``checkpoint_every`` steps), ``last`` and the loss curve."""
    if run.step % run.config.checkpoint_every == 0:
        _checkpoint(run, f"step_{run.step:07d}")
    _checkpoint(run, "last")
    label = family_of(run.config).loss_label
    plot_loss_curves({run.config.policy: run.folder / METRICS}, run.folder / "loss_curve.png", label)


def _checkpoint(run: _Run, name: str, resumable: bool = True) -> None:
    trainer_state = None
    if resumable:
        trainer_state = TrainerState(
            run.step,
            run.optimizer.state_dict(),
            run.schedule.state_dict(),
            torch.get_rng_state(),
            run.best_val,
        )
    save_checkpoint(
        run.folder / "checkpoints" / name, run.policy, run.config, run.recording, run.step, trainer_state
    )


def check_resumable(run: str | os.PathLike) -> Path:
    """The run folder, if it has a ``last`` checkpoint to resume from."""
    run = Path(run)
    if not (run / RUN_CONFIG).is_file() or not (run / "checkpoints" / "last").is_dir():
        raise CheckpointError(f"{run}: no run to resume (expected {RUN_CONFIG} and checkpoints/last)")
    return run


def load_run_config(run: str | os.PathLike) -> TrainConfig:
    """The configuration a run folder was started with."""
    path = check_resumable(run) / RUN_CONFIG
    return read_train_config(path, read_metadata(path))
