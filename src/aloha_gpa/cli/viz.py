"""``aloha-gpa view``: an episode file in the rerun viewer, or written to a recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli import families
from aloha_gpa.cli.argtypes import HelpFormatter


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``view``."""
    parser = commands.add_parser(
        "view",
        help="show an episode file (ALOHA or Panda keyframes) in the rerun viewer",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("episode", type=Path, metavar="EPISODE.hdf5", help="the episode file")
    parser.add_argument(
        "--save",
        type=Path,
        metavar="OUT.rrd",
        help="write a recording instead (headless; default: open the viewer)",
    )
    parser.set_defaults(run=_run_view)


def _run_view(args: argparse.Namespace) -> None:
    families.of_episode_file(args.episode).view(args.episode, args.save)
