"""Training-step time of the keyframe policies, measured side by side (A B C D E, A B C D E, ...).

Each policy is built at ``--preset`` (the ``gpa_*`` ones with an untrained detector of the
preset's shape: its frozen stage costs what a pretrained one does) with the trainer's AdamW, and
trained in turns on batches of the preset's size drawn from ``--data`` (keyframe task folders), so
the machine's drift falls on every policy alike. A step is forward + backward + clipping +
optimiser; loading a batch (the dataset items and their collation, what the trainer's main
process does with ``loader_workers`` 0) is timed on its own. Prints the medians and the projected
wall time of the preset's steps, and writes ``benchmarks/results/keyframe_step.json``.

    python -m benchmarks.keyframe_step --data DIR [--policies rvt2 ...] [--rounds 3] [--steps 10]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import default_collate

from aloha_gpa.data.keyframe.dataset import KeyframeDataset, keyframe_files
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector, detector_config
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES, KeyframePolicy, is_gpa
from aloha_gpa.training.config import TrainConfig, make_keyframe_train_config
from aloha_gpa.training.trainer import make_optimizer
from benchmarks.common import machine, today, write_result


def build(policy: str, data: Path, preset: str) -> tuple[KeyframePolicy, torch.optim.Optimizer, TrainConfig]:
    """The policy at the preset, its optimiser, and its training configuration."""
    config = make_keyframe_train_config(policy, [data], "unused", preset=preset)
    grasp = KeyframeGraspDetector(detector_config(config.model)).frozen_stage() if is_gpa(policy) else None
    model = KeyframePolicy(policy, config.model, bf16=config.bf16, grasp=grasp).train()
    return model, make_optimizer(model, config), config


def step(model: KeyframePolicy, optimizer: torch.optim.Optimizer, batch: dict, clip: float) -> float:
    """Seconds of one optimiser step on ``batch``."""
    start = time.perf_counter()
    loss, _ = model(batch)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(model.parameters(), clip)
    optimizer.step()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="keyframe task folder(s) parent")
    parser.add_argument(
        "--policies", nargs="+", default=list(KEYFRAME_POLICY_NAMES), choices=KEYFRAME_POLICY_NAMES
    )
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--rounds", type=int, default=3, help="turns of every policy")
    parser.add_argument("--steps", type=int, default=10, help="timed steps per policy and round")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps per policy first")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    built = {policy: build(policy, args.data, args.preset) for policy in args.policies}
    first = built[args.policies[0]][2]
    model_config, batch_size = first.model, first.batch_size
    dataset = KeyframeDataset(
        keyframe_files([args.data]),
        cameras=model_config.cameras,
        max_points=model_config.max_points,
        bounds=model_config.bounds,
    )
    rng = np.random.default_rng(0)
    load_times: list[float] = []

    def next_batch() -> dict:
        start = time.perf_counter()
        batch = default_collate([dataset[int(i)] for i in rng.integers(len(dataset), size=batch_size)])
        load_times.append(time.perf_counter() - start)
        return batch

    for model, optimizer, config in built.values():
        for _ in range(args.warmup):
            step(model, optimizer, next_batch(), config.grad_clip)
    times: dict[str, list[float]] = {policy: [] for policy in args.policies}
    for _ in range(args.rounds):
        for policy, (model, optimizer, config) in built.items():
            for _ in range(args.steps):
                times[policy].append(step(model, optimizer, next_batch(), config.grad_clip))
    loading = float(np.median(load_times))
    rows = []
    for policy, (_, _, config) in built.items():
        steps, median = config.steps, float(np.median(times[policy]))
        rows.append(
            {
                "policy": policy,
                "step_s": median,
                "step_iqr_s": [float(np.percentile(times[policy], q)) for q in (25, 75)],
                "with_loading_s": median + loading,
                "preset_steps": steps,
                "preset_minutes": steps * (median + loading) / 60,
            }
        )
        print(
            f"{policy:<12} step {median:.2f} s (+ {loading:.2f} s loading)  "
            f"{steps} steps: {rows[-1]['preset_minutes']:.0f} min"
        )
    payload = {
        "machine": machine(),
        "date": today(),
        "preset": args.preset,
        "batch_size": batch_size,
        "threads": args.threads,
        "rounds": args.rounds,
        "steps_per_round": args.steps,
        "loading_s": loading,
        "rows": rows,
    }
    print(f"wrote {write_result('keyframe_step', payload)}")


if __name__ == "__main__":
    main()
