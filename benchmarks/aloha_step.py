"""Training-step time of the ALOHA policies, split into its parts, eager and compiled, side by side.

Each policy is built at ``--preset`` on ``--data`` (an ALOHA recording; the ``gpa_*`` ones with an
untrained detector of the real one's shape, frozen as a pretrained one is) with the trainer's
AdamW, and trained in turns (A B C ..., A B C ..., short turns, so the machine's drift falls on
every variant alike) on batches of the preset's size. A step is timed in four parts: loading the
batch (the dataset items and their collation, what the trainer's main process does with
``loader_workers`` 0), forward (the loss), backward, and clipping + optimiser. ``--compiled``
adds each policy once more under ``torch.compile`` (its compilation is timed on its own, outside
the medians). Prints the medians, each variant's ratio to the first policy's eager step, and the
projected wall time of the preset's steps; writes ``benchmarks/results/aloha_step.json``.

    python -m benchmarks.aloha_step --data DIR [--policies act gpa_ram] [--compiled]
        [--rounds 20] [--steps 2]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset, default_collate

from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.models.chunk.factory import build_policy
from aloha_gpa.models.chunk.gpa import GraspPoseDetector
from aloha_gpa.training.chunk.family import ChunkFamily
from aloha_gpa.training.config import TrainConfig, make_train_config
from aloha_gpa.training.trainer import make_optimizer
from benchmarks.common import machine, today, write_result

PARTS = ("load", "forward", "backward", "optimiser")


@dataclass
class Variant:
    """One policy, eager or compiled, with its optimiser and its measured parts."""

    name: str
    policy: nn.Module
    forward: nn.Module
    optimizer: torch.optim.Optimizer
    config: TrainConfig
    warmup_s: float = 0.0
    times: dict[str, list[float]] = field(default_factory=lambda: {part: [] for part in PARTS})

    def median(self, part: str) -> float:
        return float(np.median(self.times[part]))

    @property
    def step_s(self) -> float:
        return float(np.median(np.sum([self.times[part] for part in PARTS], axis=0)))


def build(policy: str, data: Path, preset: str, compiled: bool) -> tuple[Variant, Dataset]:
    """The policy at the preset (seeded), its optimiser, and its training set."""
    config = make_train_config(policy, str(data), "unused", preset=preset)
    family = ChunkFamily()
    datasets = family.datasets(config, family.read_recording(config))
    torch.manual_seed(0)
    cameras = len(config.model.act.cameras)
    detector = GraspPoseDetector(cameras) if policy.startswith("gpa_") else None
    model = build_policy(policy, config.model, datasets.normalizer, detector).train()
    forward = torch.compile(model) if compiled else model
    name = f"{policy}{' compiled' if compiled else ''}"
    return Variant(name, model, forward, make_optimizer(model, config), config), datasets.train


def step(variant: Variant, dataset: Dataset, rng: np.random.Generator) -> tuple[float, ...]:
    """One optimiser step on a random batch; the seconds of each of :data:`PARTS`."""
    marks = [time.perf_counter()]
    indices = rng.integers(len(dataset), size=variant.config.batch_size)
    batch = default_collate([dataset[int(i)] for i in indices])
    marks.append(time.perf_counter())
    loss, _ = variant.forward(batch)
    marks.append(time.perf_counter())
    variant.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    marks.append(time.perf_counter())
    nn.utils.clip_grad_norm_(variant.policy.parameters(), variant.config.grad_clip)
    variant.optimizer.step()
    marks.append(time.perf_counter())
    return tuple(np.diff(marks))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="an ALOHA recording folder")
    parser.add_argument("--policies", nargs="+", default=["act", "gpa_ram"], choices=POLICY_NAMES)
    parser.add_argument("--compiled", action="store_true", help="each policy under torch.compile too")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--rounds", type=int, default=20, help="turns of every variant")
    parser.add_argument("--steps", type=int, default=2, help="timed steps per variant and turn")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps per variant first")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    variants, datasets = [], {}
    for policy in args.policies:
        for compiled in (False, True) if args.compiled else (False,):
            variant, datasets[policy] = build(policy, args.data, args.preset, compiled)
            started = time.perf_counter()
            for _ in range(args.warmup):
                step(variant, datasets[policy], rng)
            variant.warmup_s = time.perf_counter() - started
            variants.append(variant)
    for _ in range(args.rounds):
        for variant in variants:
            policy = variant.name.split()[0]
            for _ in range(args.steps):
                for part, seconds in zip(PARTS, step(variant, datasets[policy], rng), strict=True):
                    variant.times[part].append(seconds)
    reference = variants[0].step_s
    rows = []
    print(f"{'variant':<18} {'step':>6} " + " ".join(f"{p:>9}" for p in PARTS) + "  ratio  preset steps")
    for variant in variants:
        steps = variant.config.steps
        row = {
            "variant": variant.name,
            "step_s": variant.step_s,
            **{f"{part}_s": variant.median(part) for part in PARTS},
            "ratio": variant.step_s / reference,
            "warmup_s": variant.warmup_s,
            "preset_steps": steps,
            "preset_minutes": steps * variant.step_s / 60,
        }
        rows.append(row)
        parts = " ".join(f"{variant.median(part):>9.3f}" for part in PARTS)
        print(
            f"{variant.name:<18} {variant.step_s:>6.3f} {parts}  {row['ratio']:.2f}x  "
            f"{steps}: {row['preset_minutes']:.0f} min (warm-up {variant.warmup_s:.0f} s)"
        )
    payload = {
        "machine": machine(),
        "date": today(),
        "preset": args.preset,
        "threads": args.threads,
        "rounds": args.rounds,
        "steps_per_round": args.steps,
        "rows": rows,
    }
    print(f"wrote {write_result('aloha_step', payload)}")


if __name__ == "__main__":
    main()
