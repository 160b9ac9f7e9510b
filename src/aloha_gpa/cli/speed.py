"""``aloha-gpa fps``: batch-1 inference speed of the policies on this device."""

from __future__ import annotations

import argparse

from aloha_gpa.cli.argtypes import HelpFormatter, image_size, size_text
from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES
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
        help=f"policies, of {', '.join(POLICY_NAMES + KEYFRAME_POLICY_NAMES)} (keyframe policies: one "
        "prediction = both renders, stages and decodes, the preset's point count)",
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
        help="precisions to measure (default: fp32, and bf16 where the device computes it natively)",
    )
    parser.add_argument("--preset", choices=("paper", "cpu"), default="paper", help="model size")
    parser.add_argument("--ram-mixer", choices=MIXERS, default=MIXERS[0], help="the RAM's sequence mixer")
    parser.add_argument(
        "--compile",
        action="store_true",
        help="chunked-action policies: also time them compiled (torch.compile, frozen weights) "
        "against eager, in turns",
    )
    parser.add_argument("--iterations", type=int, default=10, help="timed calls per policy")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own choice)")
    parser.set_defaults(run=_run_fps)


def _run_fps(args: argparse.Namespace) -> None:
    import torch

    from aloha_gpa.envs.aloha.constants import ACTION_SIZES, STATE_SIZE
    from aloha_gpa.evaluation.chunk.speed import SpeedSetting, compiled_rows, fps_rows
    from aloha_gpa.evaluation.timing import matmul_peak
    from aloha_gpa.precision import native_bf16
    from aloha_gpa.training.config import preset_model

    allowed = POLICY_NAMES + KEYFRAME_POLICY_NAMES
    unknown = [name for name in args.policies if name not in allowed]
    if unknown:
        raise ValueError(f"--policies: unknown {unknown}; allowed: {list(allowed)}")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    print(f"{device}, {torch.get_num_threads()} threads, batch 1, {args.preset}-size models")
    if args.precision is None:
        args.precision = ["fp32", "bf16"] if native_bf16(device) else ["fp32"]
        if args.precision == ["fp32"]:
            print("bf16 is emulated here (no AVX-512 BF16 / AMX): fp32 only; --precision bf16 forces it")
    size = 8192 if device == "cuda" else 2048  # a GPU needs large matrices to reach its roof
    dtypes = {"fp32": torch.float32, "bf16": torch.bfloat16}
    peak = {p: matmul_peak(dtypes[p], size=size, device=device) / 1e9 for p in args.precision}
    print("matmul peak: " + ", ".join(f"{p} {v:.0f} GFLOP/s" for p, v in peak.items()))
    keyframe = [name for name in args.policies if name in KEYFRAME_POLICY_NAMES]
    if keyframe and args.compile:
        raise ValueError(f"--compile: applies to the chunked-action policies, not {keyframe}")
    if keyframe:
        from aloha_gpa.evaluation.keyframe.speed import keyframe_fps_rows

        print("keyframe policies: one prediction (both renders, stages and decodes), the preset's points")
        keyframe_fps_rows(
            keyframe,
            presets=[args.preset],
            precisions=args.precision,
            iterations=args.iterations,
            device=device,
        )
    chunked = [name for name in args.policies if name in POLICY_NAMES]
    if not chunked:
        return
    print(f"chunked-action policies: {size_text(args.image_size)} images, a fresh chunk per call")
    act = preset_model(args.preset, ("top",), STATE_SIZE, ACTION_SIZES["joint"])
    setting = SpeedSetting(args.n_cameras, args.image_size, act, args.ram_mixer, args.iterations, device)
    fps_rows(chunked, setting, args.precision)
    if args.compile:
        print("eager against compiled (the first compiled call compiles), timed in turns")
        compiled_rows(chunked, setting, args.precision)
