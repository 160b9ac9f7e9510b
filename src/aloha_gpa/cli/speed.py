"""``aloha-gpa fps``: batch-1 inference speed of the policies on this device."""

from __future__ import annotations

import argparse

from aloha_gpa.cli import families
from aloha_gpa.cli.argtypes import HelpFormatter, height_by_width, size_text
from aloha_gpa.cli.chunk import PAPER_INPUT_SIZE
from aloha_gpa.cli.scope import CHUNK, FlagScope
from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES
from aloha_gpa.models.ram import MIXERS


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
        "--precision",
        nargs="+",
        choices=("fp32", "bf16"),
        help="precisions to measure (default: fp32, and bf16 where the device computes it natively)",
    )
    parser.add_argument("--preset", choices=("paper", "cpu"), default="paper", help="model size")
    parser.add_argument("--iterations", type=int, default=10, help="timed calls per policy")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own choice)")
    scope = FlagScope()
    scope.add(
        parser,
        "--n-cameras",
        owner=CHUNK,
        type=int,
        nargs="+",
        metavar="N",
        help="camera counts to measure, 1..4 (default: 1)",
    )
    scope.add(
        parser,
        "--input-size",
        owner=CHUNK,
        type=height_by_width,
        metavar="HxW",
        help=f"the policy's frames (default: {size_text(PAPER_INPUT_SIZE)})",
    )
    scope.add(
        parser,
        "--ram-mixer",
        owner=CHUNK,
        choices=MIXERS,
        help=f"the RAM's sequence mixer (default: {MIXERS[0]})",
    )
    scope.add(
        parser,
        "--compile",
        owner=CHUNK,
        action="store_true",
        help="also time them compiled (torch.compile, frozen weights) against eager, in turns",
    )
    parser.set_defaults(run=_run_fps, scope=scope)


def _run_fps(args: argparse.Namespace) -> None:
    import torch

    from aloha_gpa.evaluation.timing import matmul_peak
    from aloha_gpa.precision import native_bf16

    chosen = {family.name: [] for family in families.FAMILIES.values()}
    for name in args.policies:
        chosen[families.of_policy(name, "--policies").name].append(name)
    present = set().union(*(families.FAMILIES[name].owners for name, policies in chosen.items() if policies))
    args.scope.reject_others(args, present, f"--policies {' '.join(args.policies)} has none")
    args.ram_mixer = args.ram_mixer or MIXERS[0]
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
    for name in ("keyframe", "chunk"):  # the keyframe rows first, as they always came
        if chosen[name]:
            families.FAMILIES[name].fps(args, chosen[name], device)
