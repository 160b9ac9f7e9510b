"""``aloha-gpa train`` and ``aloha-gpa pretrain-grasp``: argument parsing around the library calls."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli.argtypes import HelpFormatter, image_size
from aloha_gpa.envs import SUITES
from aloha_gpa.models.keyframe.language import LANGUAGE_ENCODERS
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES
from aloha_gpa.models.ram import MIXERS
from aloha_gpa.training.config import ALL_POLICY_NAMES, PRESETS, TrainConfig

PRESET_DEFAULT = "(default: the preset's)"
DEFAULT_CAMERAS = list(SUITES["aloha"].default_cameras)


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
        help="folder of episodes (required unless --resume); keyframe policies: task folders or their parent",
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
    train.add_argument(
        "--lr-backbone", type=float, help=f"learning rate of the ResNet trunk {PRESET_DEFAULT}"
    )
    train.add_argument(
        "--image-size", type=image_size, metavar="HxW", help=f"frames are resized to this {PRESET_DEFAULT}"
    )
    train.add_argument("--chunk-size", type=int, help=f"actions per chunk (ACT's k) {PRESET_DEFAULT}")
    train.add_argument(
        "--cameras", nargs="+", default=DEFAULT_CAMERAS, metavar="CAMERA", help="cameras the policy sees"
    )
    train.add_argument("--seed", type=int, help="seeds split, model, batch order, dropout (default: 0)")
    train.add_argument("--loader-workers", type=int, help=f"DataLoader worker processes {PRESET_DEFAULT}")
    train.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        help="bf16 autocast (default: the preset's; cpu: on where the hardware computes bf16)",
    )
    train.add_argument("--ram-mixer", choices=MIXERS, help=f"the RAM's sequence mixer (default: {MIXERS[0]})")
    train.add_argument(
        "--backbone-weights", help="local ResNet18 weights file, e.g. ImageNet's (default: random init)"
    )
    train.add_argument(
        "--grasp-checkpoint", type=Path, help="pretrained detector folder for gpa_* (default: none)"
    )
    train.add_argument(
        "--pretrain-grasp", action="store_true", help="gpa_*: pretrain the detector first (into RUN/grasp)"
    )
    _add_keyframe_options(train)
    train.set_defaults(run=_run_train)


def _add_keyframe_options(train: argparse.ArgumentParser) -> None:
    """The options of the keyframe policies (Panda)."""
    train.add_argument(
        "--tasks",
        nargs="+",
        default=["all"],
        metavar="TASK",
        help=f"keyframe policies ({', '.join(KEYFRAME_POLICY_NAMES)}): tasks to train on, or all",
    )
    train.add_argument(
        "--language",
        choices=LANGUAGE_ENCODERS,
        help="keyframe policies: instruction encoder (default: learned; clip needs --clip-weights)",
    )
    train.add_argument(
        "--clip-weights", help="keyframe policies: a local CLIP RN50 weights file (default: none)"
    )
    train.add_argument(
        "--view-resolution",
        type=int,
        metavar="PX",
        help="keyframe policies: side of the rendered virtual views, a multiple of the patch size "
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
        help="folder of episodes (required); Panda: task folders or their parent (a keyframe detector)",
    )
    grasp.add_argument(
        "--tasks", nargs="+", default=["all"], metavar="TASK", help="Panda data: tasks to use, or all"
    )
    grasp.add_argument("--preset", choices=PRESETS, default="cpu", help="image size and schedule")
    grasp.add_argument("--out", type=Path, help="detector folder (default: runs/grasp_<data folder>)")
    grasp.add_argument("--steps", type=int, help=f"optimiser steps {PRESET_DEFAULT}")
    grasp.add_argument("--batch-size", type=int, help=f"items per step {PRESET_DEFAULT}")
    grasp.add_argument(
        "--image-size", type=image_size, metavar="HxW", help=f"frames are resized to this {PRESET_DEFAULT}"
    )
    grasp.add_argument(
        "--cameras", nargs="+", default=DEFAULT_CAMERAS, metavar="CAMERA", help="cameras the detector sees"
    )
    grasp.add_argument("--seed", type=int, help="seeds the split, the model and the sampler (default: 0)")
    grasp.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        help="bf16 autocast (default: the preset's; cpu: on where the hardware computes bf16)",
    )
    grasp.set_defaults(run=_run_pretrain_grasp)


def _print_detector(meta: dict, out: Path) -> None:
    errors = meta["validation"]
    print(
        f"grasp detector: {meta['train_frames']} train / {meta['val_frames']} val frames; validation "
        f"position error {100 * errors['position_error_m']:.1f} cm, rotation (6-D L1 per entry) "
        f"{errors['rotation_error']:.3f}, validity accuracy {errors['validity_accuracy']:.1%}"
    )
    print(f"detector: {out}")


def _is_keyframe_data(folders: list[Path]) -> bool:
    from aloha_gpa.data.keyframe.dataset import keyframe_files

    try:
        return bool(keyframe_files(folders))
    except ValueError:
        return False


def _print_keyframe_detector(meta: dict, out: Path) -> None:
    errors = meta["validation"]

    def number(value: float | None, unit: str) -> str:
        return "-" if value is None else f"{value:.1f} {unit}"

    print(
        f"keyframe grasp detector: {meta['train_items']} train / {meta['val_items']} val items; validation "
        f"position error {number(errors['position_error_mm'], 'mm')}, rotation error "
        f"{number(errors['rotation_error_deg'], 'deg')} ({errors['pending_samples']} with a grasp pending), "
        f"pending accuracy {errors['pending_accuracy']:.1%}"
    )
    for task, values in errors["tasks"].items():
        print(
            f"  {task:<30} position {number(values['position_error_mm'], 'mm'):>10}  rotation "
            f"{number(values['rotation_error_deg'], 'deg'):>9}  pending {values['pending_accuracy']:.0%}"
        )
    print(f"detector: {out}")


def _pretrain_keyframe_grasp(args: argparse.Namespace, out: Path, **schedule: int | None) -> Path:
    """Pretrain a keyframe detector on ``args.data`` / ``args.tasks`` with ``args.preset``."""
    from aloha_gpa.training.keyframe.grasp import make_keyframe_grasp_config, pretrain_keyframe_grasp

    tasks = None if args.tasks == ["all"] else args.tasks
    config = make_keyframe_grasp_config(
        args.data, out, tasks=tasks, preset=args.preset, seed=args.seed, bf16=args.bf16, **schedule
    )
    _print_keyframe_detector(pretrain_keyframe_grasp(config), out)
    return out


def _run_pretrain_grasp(args: argparse.Namespace) -> None:
    from aloha_gpa.training import make_grasp_config, pretrain_grasp

    if _is_keyframe_data(args.data):
        out = args.out or Path("runs") / f"grasp_{args.data[0].name}"
        _pretrain_keyframe_grasp(args, out, steps=args.steps, batch_size=args.batch_size)
        return
    if len(args.data) != 1 or args.tasks != ["all"]:
        raise ValueError("pretrain-grasp: ALOHA data is one folder (--tasks applies to Panda data)")
    args.data = args.data[0]
    out = args.out or Path("runs") / f"grasp_{args.data.name}"
    config = make_grasp_config(
        args.data,
        out,
        preset=args.preset,
        steps=args.steps,
        batch_size=args.batch_size,
        image_size=args.image_size,
        seed=args.seed,
        bf16=args.bf16,
    )
    _print_detector(pretrain_grasp(config, cameras=tuple(args.cameras)), out)


def _check_train_args(args: argparse.Namespace) -> None:
    if args.policy is None or args.data is None:
        raise ValueError("train: --policy and --data are required (or --resume RUN)")
    keyframe = args.policy in KEYFRAME_POLICY_NAMES
    if not keyframe and len(args.data) != 1:
        raise ValueError(f"--data: {args.policy} trains on one folder, got {len(args.data)}")
    if not keyframe and args.tasks != ["all"]:
        raise ValueError(f"--tasks: applies to the keyframe policies {list(KEYFRAME_POLICY_NAMES)}")
    if not keyframe and args.view_resolution is not None:
        raise ValueError(f"--view-resolution: applies to the keyframe policies {list(KEYFRAME_POLICY_NAMES)}")


def _keyframe_config(args: argparse.Namespace) -> TrainConfig:
    from aloha_gpa.training import make_keyframe_train_config

    _check_train_args(args)
    tasks = None if args.tasks == ["all"] else args.tasks
    out = args.out or Path("runs") / f"{args.policy}_{args.data[0].name}"
    model = {"mixer": args.ram_mixer, "language": args.language, "clip_weights": args.clip_weights}
    model["resolution"] = args.view_resolution
    grasp = str(args.grasp_checkpoint) if args.grasp_checkpoint else None
    if args.pretrain_grasp and args.policy.startswith("gpa_") and grasp is None:
        grasp = str(_pretrain_keyframe_grasp(args, Path(out) / "grasp"))  # the preset's schedule
    return make_keyframe_train_config(
        args.policy,
        args.data,
        out,
        tasks=tasks,
        preset=args.preset,
        model_overrides={k: v for k, v in model.items() if v is not None},
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        loader_workers=args.loader_workers,
        bf16=args.bf16,
        grasp_checkpoint=grasp,
    )


def _chunk_config(args: argparse.Namespace) -> TrainConfig:
    from aloha_gpa.training import make_grasp_config, make_train_config, pretrain_grasp

    _check_train_args(args)
    args.data = args.data[0]
    out = args.out or Path("runs") / f"{args.policy}_{args.data.name}"
    model = {
        "chunk_size": args.chunk_size,
        "ram_mixer": args.ram_mixer,
        "backbone_weights": args.backbone_weights,
    }
    config = make_train_config(
        args.policy,
        args.data,
        out,
        preset=args.preset,
        cameras=tuple(args.cameras),
        model_overrides={k: v for k, v in model.items() if v is not None},
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        lr_backbone=args.lr_backbone,
        image_size=args.image_size,
        seed=args.seed,
        loader_workers=args.loader_workers,
        bf16=args.bf16,
        grasp_checkpoint=str(args.grasp_checkpoint) if args.grasp_checkpoint else None,
    )
    if args.pretrain_grasp and config.policy.startswith("gpa_") and config.grasp_checkpoint is None:
        grasp_out = Path(config.out) / "grasp"
        grasp = make_grasp_config(
            config.data,
            grasp_out,
            preset=config.preset,
            image_size=config.image_size,
            seed=config.seed,
            bf16=args.bf16,
        )
        _print_detector(pretrain_grasp(grasp, cameras=config.model.act.cameras), grasp_out)
        config.grasp_checkpoint = str(grasp_out)
    return config


def _resumed_config(args: argparse.Namespace) -> TrainConfig:
    """The run's configuration, with ``--steps`` and ``--bf16`` / ``--no-bf16`` applied (a run
    begun under bf16 on a machine with AMX may go on in fp32 on one that emulates bf16)."""
    from aloha_gpa.precision import native_bf16
    from aloha_gpa.training import load_run_config

    config = load_run_config(args.resume)
    if args.steps is not None:
        config.steps = args.steps
    if args.bf16 is not None:
        config.bf16 = args.bf16
        if not config.is_keyframe:
            config.model.inference.bf16 = args.bf16
    elif config.bf16 and not native_bf16():
        print("this run trains under bf16, which this machine emulates (many times slower); "
              "--no-bf16 goes on in fp32")  # fmt: skip
    return config


def _run_train(args: argparse.Namespace) -> None:
    from aloha_gpa.training import train

    if args.resume is not None:
        config = _resumed_config(args)
        print(f"resuming {args.resume} ({config.policy}) up to step {config.steps}")
    elif args.policy in KEYFRAME_POLICY_NAMES:
        config = _keyframe_config(args)
    else:
        config = _chunk_config(args)
    summary = train(config, resume=args.resume is not None)
    if summary.stopped:
        print(f"stopped by SIGTERM at step {summary.step} (checkpoints/last); continue with: "
              f"aloha-gpa train --resume {summary.run}")  # fmt: skip
    best = f"{summary.best_val_loss:.4f}" if summary.best_val_loss is not None else "-"
    print(
        f"trained {config.policy} to step {summary.step} in {summary.seconds / 60:.1f} min "
        f"({summary.seconds_per_step:.3f} s/step); last train loss {summary.train_loss:.4f}, best val {best}"
    )
    print(f"run: {summary.run} (checkpoints/, metrics.jsonl, loss_curve.png)")
