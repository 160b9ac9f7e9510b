"""The ``aloha-gpa`` command: each subcommand parses its arguments and calls one library function.

One module per command group: ``data`` (generate, inspect, export-lerobot), ``training`` (train,
pretrain-grasp), ``evaluation`` (eval), ``viz`` (view), ``speed`` (fps).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from aloha_gpa.cli import data, evaluation, speed, training, viz
from aloha_gpa.cli.argtypes import HelpFormatter

COMMAND_GROUPS = (data, training, evaluation, viz, speed)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog="aloha-gpa",
        description="Learning precise bimanual manipulation from demonstrations (GPA-RAM).",
        formatter_class=HelpFormatter,
    )
    commands = parser.add_subparsers(required=True, metavar="COMMAND")
    for group in COMMAND_GROUPS:
        group.add_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``aloha-gpa``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except (ValueError, RuntimeError) as error:  # EpisodeFormatError and CheckpointError are ValueErrors
        print(f"aloha-gpa: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("aloha-gpa: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
