"""``aloha-gpa train`` and ``aloha-gpa pretrain-grasp``: argument parsing around the library calls."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli import families
from aloha_gpa.cli.argtypes import HelpFormatter, height_by_width
from aloha_gpa.cli.chunk import DEFAULT_CAMERAS
from aloha_gpa.cli.scope import CHUNK, KEYFRAME, FlagScope
from aloha_gpa.models.keyframe.language import LANGUAGE_ENCODERS
from aloha_gpa.models.ram import MIXERS
from aloha_gpa.training.config import ALL_POLICY_NAMES, PRESETS, TrainConfig

PRESET_DEFAULT = "(default: the preset's)"
CAMERAS_DEFAULT = f"(default: {' '.join(DEFAULT_CAMERAS)})"
RESUME_FLAGS = ("resume", "steps", "bf16")
"""What ``train --resume`` takes: the run's own configuration holds the rest."""


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``train`` and ``pretrain-grasp``."""
    _add_train(commands)
    _add_pretrain_grasp(commands)


def _add_train(commands: argparse._SubParsersAction) -> None:
    train = commands.add_parser(
        "train", help="train a policy on recorded demonstrations", formatter_class=HelpFormatter
    )
    train.add_argument(
        "--policy", choices=ALL_POLICY_NAMES, help="policy to train (required unless --resume)"
    )
    train.add_argument(
        "--data",
        type=Path,
        nargs="+",
        help="chunk policies: one folder of episodes; keyframe policies: task folders or their parent "
        "(required unless --resume)",
    )
    train.add_argument("--preset", choices=PRESETS, default="cpu", help="model size and training schedule")
    train.add_argument("--out", type=Path, help="run folder (default: runs/<policy>_<data folder>)")
    train.add_argument(
        "--resume", type=Path, metavar="RUN", help="continue this run folder (default: a new run)"
    )
    train.add_argument(
        "--steps", type=int, help=f"total optimiser steps; a resumed run may extend {PRESET_DEFAULT}"
    )
    train.add_argument("--batch-size", type=int, help=f"items per step {PRESET_DEFAULT}")
    train.add_argument("--lr", type=float, help=f"learning rate {PRESET_DEFAULT}")
    train.add_argument("--seed", type=int, help="seeds split, model, batch order, dropout (default: 0)")
    train.add_argument("--loader-workers", type=int, help=f"DataLoader worker processes {PRESET_DEFAULT}")
    train.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        help="bf16 autocast (default: the preset's; cpu: on where the hardware computes bf16)",
    )
    train.add_argument("--ram-mixer", choices=MIXERS, help=f"the RAM's sequence mixer (default: {MIXERS[0]})")
    train.add_argument(
        "--grasp-checkpoint", type=Path, help="pretrained detector folder for gpa_* (default: none)"
    )
    train.add_argument(
        "--pretrain-grasp", action="store_true", help="gpa_*: pretrain the detector first (into RUN/grasp)"
    )
    scope = FlagScope()
    _add_chunk_options(train, scope)
    _add_keyframe_options(train, scope)
    resume_defaults = {dest: value for dest, value in vars(train.parse_args([])).items() if dest != "run"}
    train.set_defaults(run=_run_train, scope=scope, resume_defaults=resume_defaults)


def _add_chunk_options(train: argparse.ArgumentParser, scope: FlagScope) -> None:
    """The options of the chunk policies (ALOHA)."""
    scope.add(
        train,
        "--lr-backbone",
        owner=CHUNK,
        type=float,
        help=f"learning rate of the ResNet trunk {PRESET_DEFAULT}",
    )
    scope.add(
        train,
        "--input-size",
        owner=CHUNK,
        type=height_by_width,
        metavar="HxW",
        help=f"the policy's frames are resized to this {PRESET_DEFAULT}",
    )
    scope.add(
        train, "--chunk-size", owner=CHUNK, type=int, help=f"actions per chunk (ACT's k) {PRESET_DEFAULT}"
    )
    scope.add(
        train,
        "--cameras",
        owner=CHUNK,
        nargs="+",
        metavar="CAMERA",
        help=f"cameras the policy sees {CAMERAS_DEFAULT}",
    )
    scope.add(
        train,
        "--backbone-weights",
        owner=CHUNK,
        help="local ResNet18 weights file, e.g. ImageNet's (default: random init)",
    )


def _add_keyframe_options(train: argparse.ArgumentParser, scope: FlagScope) -> None:
    """The options of the keyframe policies (Panda)."""
    scope.add(
        train,
        "--tasks",
        owner=KEYFRAME,
        nargs="+",
        metavar="TASK",
        help="tasks to train on, or all (default: all)",
    )
    scope.add(
        train,
        "--language",
        owner=KEYFRAME,
        choices=LANGUAGE_ENCODERS,
        help="instruction encoder (default: learned; clip needs --clip-weights)",
    )
    scope.add(train, "--clip-weights", owner=KEYFRAME, help="a local CLIP RN50 weights file (default: none)")
    scope.add(
        train,
        "--view-resolution",
        owner=KEYFRAME,
        type=int,
        metavar="PX",
        help="side of the rendered virtual views, a multiple of the patch size "
        "(default: the preset's; cpu 64, paper 224)",
    )


def _add_pretrain_grasp(commands: argparse._SubParsersAction) -> None:
    grasp = commands.add_parser(
        "pretrain-grasp", help="pretrain the GPA grasp-pose detector", formatter_class=HelpFormatter
    )
    grasp.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        help="one ALOHA folder of episodes (a chunk policies' detector) or Panda task folders or their "
        "parent (a keyframe policies' detector) (required)",
    )
    grasp.add_argument("--preset", choices=PRESETS, default="cpu", help="image size and schedule")
    grasp.add_argument("--out", type=Path, help="detector folder (default: runs/grasp_<data folder>)")
    grasp.add_argument("--steps", type=int, help=f"optimiser steps {PRESET_DEFAULT}")
    grasp.add_argument("--batch-size", type=int, help=f"items per step {PRESET_DEFAULT}")
    grasp.add_argument("--seed", type=int, help="seeds the split, the model and the sampler (default: 0)")
    grasp.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        help="bf16 autocast (default: the preset's; cpu: on where the hardware computes bf16)",
    )
    scope = FlagScope()
    scope.add(
        grasp,
        "--input-size",
        owner=CHUNK,
        type=height_by_width,
        metavar="HxW",
        help=f"frames are resized to this {PRESET_DEFAULT}",
    )
    scope.add(
        grasp,
        "--cameras",
        owner=CHUNK,
        nargs="+",
        metavar="CAMERA",
        help=f"cameras the detector sees {CAMERAS_DEFAULT}",
    )
    scope.add(
        grasp,
        "--tasks",
        owner=KEYFRAME,
        nargs="+",
        metavar="TASK",
        help="tasks to use, or all (default: all)",
    )
    grasp.set_defaults(run=_run_pretrain_grasp, scope=scope)


def _run_pretrain_grasp(args: argparse.Namespace) -> None:
    family = families.of_data(args.data)
    families.reject_other_family(args.scope, args, family, f"--data {args.data[0]}")
    family.pretrain_grasp(args)


def _resumed_config(args: argparse.Namespace) -> TrainConfig:
    """The run's configuration, with ``--steps`` and ``--bf16`` / ``--no-bf16`` applied (a run
    begun under bf16 on a machine with AMX may go on in fp32 on one that emulates bf16)."""
    from aloha_gpa.precision import native_bf16
    from aloha_gpa.training import load_run_config

    given = [
        dest
        for dest, default in args.resume_defaults.items()
        if dest not in RESUME_FLAGS and getattr(args, dest) != default
    ]
    if given:
        flag = "--" + given[0].replace("_", "-")
        raise ValueError(
            f"{flag}: a resumed run keeps its configuration; --resume takes only --steps and --bf16"
        )
    config = load_run_config(args.resume)
    if args.steps is not None:
        config.steps = args.steps
    if args.bf16 is not None:
        config.set_bf16(args.bf16)
    elif config.bf16 and not native_bf16():
        print(
            "this run trains under bf16, which this machine emulates (many times slower); "
            "--no-bf16 goes on in fp32"
        )
    return config


def _new_config(args: argparse.Namespace) -> TrainConfig:
    if args.policy is None or args.data is None:
        raise ValueError("train: --policy and --data are required (or --resume RUN)")
    family = families.of_policy(args.policy)
    families.reject_other_family(args.scope, args, family, args.policy)
    return family.train_config(args)


def _run_train(args: argparse.Namespace) -> None:
    from aloha_gpa.training import train

    if args.resume is not None:
        config = _resumed_config(args)
        print(f"resuming {args.resume} ({config.policy}) up to step {config.steps}")
    else:
        config = _new_config(args)
    summary = train(config, resume=args.resume is not None)
    if summary.stopped:
        print(
            f"stopped by SIGTERM at step {summary.step} (checkpoints/last); continue with: "
            f"aloha-gpa train --resume {summary.run}"
        )
    best = f"{summary.best_val_loss:.4f}" if summary.best_val_loss is not None else "-"
    print(
        f"trained {config.policy} to step {summary.step} in {summary.seconds / 60:.1f} min "
        f"({summary.seconds_per_step:.3f} s/step); last train loss {summary.train_loss:.4f}, best val {best}"
    )
    print(f"run: {summary.run} (checkpoints/, metrics.jsonl, loss_curve.png)")
