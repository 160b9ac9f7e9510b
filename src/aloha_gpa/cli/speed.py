"""``aloha-gpa fps``: batch-1 inference speed of the policies on this device."""

from __future__ import annotations

import argparse

from aloha_gpa.cli.argtypes import HelpFormatter, image_size, size_text
from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.models.ram import MIXERS

PAPER_IMAGE_SIZE = (480, 640)
"""ACT's (and the paper's) camera images."""


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``fps``."""
    parser = commands.add_parser(
        "fps", help="batch-1 inference speed of the policies on this device", formatter_class=HelpFormatter
    )
    parser.add_argument(
        "--policies",
        nargs="+",
        default=list(POLICY_NAMES),
        metavar="NAME",
        help=f"policies, of {', '.join(POLICY_NAMES)}",
    )
    parser.add_argument(
        "--n-cameras", type=int, nargs="+", default=[1], metavar="N", help="camera counts to measure (1..4)"
    )
    parser.add_argument(
        "--image-size",
        type=image_size,
        default=PAPER_IMAGE_SIZE,
        metavar="HxW",
        help=f"image size (default: {size_text(PAPER_IMAGE_SIZE)})",
    )
    parser.add_argument(
        "--precision",
        nargs="+",
        choices=("fp32", "bf16"),
        default=["fp32", "bf16"],
        help="precisions to measure",
    )
    parser.add_argument("--preset", choices=("paper", "cpu"), default="paper", help="model size")
    parser.add_argument("--ram-mixer", choices=MIXERS, default=MIXERS[0], help="the RAM's sequence mixer")
    parser.add_argument("--iterations", type=int, default=10, help="timed calls per policy")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own choice)")
    parser.set_defaults(run=_run_fps)


def _run_fps(args: argparse.Namespace) -> None:
    import torch

    from aloha_gpa.envs.aloha.constants import ACTION_SIZES, STATE_SIZE
    from aloha_gpa.evaluation.speed import fps_rows, matmul_peak
    from aloha_gpa.training.config import preset_model

    unknown = [name for name in args.policies if name not in POLICY_NAMES]
    if unknown:
        raise ValueError(f"--policies: unknown {unknown}; allowed: {list(POLICY_NAMES)}")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    act = preset_model(args.preset, ("top",), STATE_SIZE, ACTION_SIZES["joint"])
    print(
        f"{device}, {torch.get_num_threads()} threads, batch 1, {args.preset}-size model, "
        f"{size_text(args.image_size)} images, a fresh chunk per call"
    )
    if device == "cpu":
        peak = {
            p: matmul_peak(torch.float32 if p == "fp32" else torch.bfloat16) / 1e9 for p in args.precision
        }
        print("matmul peak: " + ", ".join(f"{p} {v:.0f} GFLOP/s" for p, v in peak.items()))
    fps_rows(
        args.policies,
        cameras=args.n_cameras,
        image_size=args.image_size,
        precisions=args.precision,
        act=act,
        ram_mixer=args.ram_mixer,
        iterations=args.iterations,
        device=device,
    )
