"""``aloha-gpa eval``: a trained policy (or the scripted demos) in simulation: ALOHA per-stage rates,
Panda keyframe policies per task."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli import families
from aloha_gpa.cli.argtypes import HelpFormatter
from aloha_gpa.cli.scope import ALOHA_TASKS, CHUNK, KEYFRAME, OWNER_OF_SUITE, FlagScope
from aloha_gpa.envs import SUITES, suite_of
from aloha_gpa.evaluation.results import EVAL_SEED

ALOHA = SUITES["aloha"]
PANDA = SUITES["panda"]


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``eval``."""
    parser = commands.add_parser(
        "eval",
        help="evaluate a trained policy (or the scripted demos) in sim",
        formatter_class=HelpFormatter,
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--checkpoint", type=Path, metavar="RUN", help="run or checkpoint folder (required unless --oracle)"
    )
    source.add_argument("--oracle", action="store_true", help="replay the scripted demos (needs --task)")
    parser.add_argument(
        "--task",
        choices=(*ALOHA.tasks, *PANDA.tasks),
        help="task of --oracle (a Panda task replays its demos' keyframes); a chunk checkpoint's own "
        "task (default: the checkpoint's)",
    )
    parser.add_argument("--episodes", type=int, default=50, help="episodes (keyframe policies: per task)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED, help="seed of the first episode")
    _add_output_options(parser)
    scope = FlagScope()
    scope.add(
        parser,
        "--tasks",
        owner=KEYFRAME,
        nargs="+",
        metavar="TASK",
        help="Panda tasks to evaluate, or all (default: all the checkpoint's)",
    )
    _add_chunk_options(parser, scope)
    parser.set_defaults(run=_run_eval, scope=scope)


def _add_chunk_options(parser: argparse.ArgumentParser, scope: FlagScope) -> None:
    """The options of the chunk policies and the ALOHA oracle."""
    scope.add(
        parser,
        "--hz",
        owner=ALOHA_TASKS,
        type=int,
        choices=ALOHA.control_rates,
        help=f"control rate (default: the checkpoint's; {ALOHA.control_rates[0]} for --oracle)",
    )
    scope.add(
        parser,
        "--envs",
        owner=ALOHA_TASKS,
        type=int,
        dest="num_envs",
        metavar="N",
        help="environments stepped in parallel, processes when > 1 (default: 1)",
    )
    scope.add(
        parser,
        "--video",
        owner=ALOHA_TASKS,
        type=Path,
        metavar="DIR",
        help="one mp4 per episode of the first camera (default: no videos)",
    )
    scope.add(
        parser, "--fast-render", owner=ALOHA_TASKS, action="store_true", help="no shadows, no multisampling"
    )
    scope.add(
        parser,
        "--temporal-ensemble",
        owner=CHUNK,
        type=float,
        metavar="M",
        help="ACT's ensembling coefficient, e.g. 0.01 (default: off, the action queue)",
    )
    scope.add(
        parser,
        "--compile",
        owner=CHUNK,
        action="store_true",
        help="infer with the network compiled by torch.compile (the first chunk compiles; worth it for "
        "paper-size models)",
    )


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    """Where an evaluation's records go: the rerun recording and eval_info.json."""
    parser.add_argument(
        "--rerun",
        type=Path,
        metavar="OUT.rrd",
        help="record every step (ALOHA: needs --envs 1; default: no recording)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="folder of eval_info.json and of episodes.jsonl, the finished episodes: a rerun with the "
        "same --out runs only the missing ones (default: outputs/eval/<run>[_<hz>hz])",
    )


def _run_eval(args: argparse.Namespace) -> None:
    if args.oracle:
        if args.task is None:
            raise ValueError("--oracle needs --task")
        suite = suite_of(args.task).name
        subject = f"--oracle replays the scripted demos of {args.task}"
        args.scope.reject_others(args, {OWNER_OF_SUITE[suite]}, subject)
        families.of_task(args.task).oracle(args)
        return
    family = families.of_checkpoint(args.checkpoint)
    args.scope.reject_others(args, family.owners, f"{args.checkpoint} holds a {family.name} policy")
    family.evaluate(args)
