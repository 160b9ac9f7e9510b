"""``aloha-gpa generate``, ``inspect`` and ``export-lerobot``: recording demonstrations, reading
them, and writing them as a LeRobotDataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli import families
from aloha_gpa.cli.argtypes import HelpFormatter, height_by_width, size_text
from aloha_gpa.cli.scope import ALOHA_TASKS, OWNER_OF_SUITE, PANDA_TASKS, FlagScope
from aloha_gpa.data import folders
from aloha_gpa.envs import SUITES, EnvConfig, RenderConfig, suite_of
from aloha_gpa.envs.config import DEFAULT_SHADOW_SIZE

ALOHA = SUITES["aloha"]
PANDA = SUITES["panda"]
ALL_TASKS = (*ALOHA.tasks, *PANDA.tasks)
ALL_CAMERAS = tuple(dict.fromkeys((*ALOHA.cameras, *PANDA.cameras)))
DEFAULT_EPISODES = {"aloha": 50, "panda": 100}
SUITE_NAMES = {"aloha": "an ALOHA", "panda": "a Panda"}


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``generate``, ``inspect`` and ``export-lerobot``."""
    _add_generate(commands)
    parser = commands.add_parser(
        "inspect", help="summarise episode files or folders", formatter_class=HelpFormatter
    )
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH", help="episode files or data folders")
    parser.set_defaults(run=_run_inspect)
    parser = commands.add_parser(
        "export-lerobot",
        help="write an ALOHA recording as a LeRobotDataset (v3.0 layout)",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("data", type=Path, metavar="DATA", help="ALOHA recording folder (aloha-gpa generate)")
    parser.add_argument("out", type=Path, metavar="OUT", help="dataset folder to create (new or empty)")
    parser.set_defaults(run=_run_export_lerobot)


def _add_generate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "generate", help="record scripted demonstrations to HDF5", formatter_class=HelpFormatter
    )
    parser.add_argument("--task", required=True, choices=ALL_TASKS, help="task to record (required)")
    parser.add_argument("--episodes", type=int, help="episodes to write (default: ALOHA 50, Panda 100)")
    parser.add_argument(
        "--hz", type=int, help="control rate (ALOHA: 50 or 100; Panda: 20; default: the suite's first)"
    )
    parser.add_argument(
        "--cameras",
        nargs="+",
        choices=ALL_CAMERAS,
        metavar="CAMERA",
        help=f"cameras to record (default: the suite's: ALOHA {', '.join(ALOHA.default_cameras)}; "
        f"Panda {', '.join(PANDA.default_cameras)})",
    )
    parser.add_argument(
        "--image-size",
        type=height_by_width,
        metavar="HxW",
        help=f"frame size (default: ALOHA {size_text(ALOHA.default_image_size)}, "
        f"Panda {size_text(PANDA.default_image_size)})",
    )
    parser.add_argument("--out", type=Path, help="output folder (default: data/<task>_<hz>hz)")
    parser.add_argument("--workers", type=int, default=1, help="recording processes")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument(
        "--compression", choices=folders.COMPRESSIONS, default="lzf", help="image compression"
    )
    parser.add_argument(
        "--fast-render", action="store_true", help="no shadows, no multisampling (Panda tasks: always)"
    )
    scope = FlagScope()
    _add_aloha_options(parser, scope)
    _add_panda_options(parser, scope)
    parser.set_defaults(run=_run_generate, scope=scope)


def _add_aloha_options(parser: argparse.ArgumentParser, scope: FlagScope) -> None:
    scope.add(
        parser, "--keep-failures", owner=ALOHA_TASKS, action="store_true", help="write failed episodes too"
    )
    scope.add(
        parser,
        "--shadow-size",
        owner=ALOHA_TASKS,
        type=int,
        metavar="N",
        help=f"shadow-map side in texels (default: {DEFAULT_SHADOW_SIZE}; the scene's own 4096 is 1.5x "
        "slower and looks the same)",
    )
    scope.add(
        parser,
        "--physics",
        owner=ALOHA_TASKS,
        choices=ALOHA.physics_profiles,
        help=f"physics profile (default: {ALOHA.physics_profiles[0]})",
    )
    scope.add(
        parser,
        "--noise",
        owner=ALOHA_TASKS,
        type=float,
        help="per-step xyz noise (m) of the script (default: 0)",
    )


def _add_panda_options(parser: argparse.ArgumentParser, scope: FlagScope) -> None:
    scope.add(
        parser,
        "--variations",
        owner=PANDA_TASKS,
        nargs="+",
        metavar="V",
        help="variations to cycle through, or all (default: all)",
    )
    scope.add(
        parser,
        "--image-every",
        owner=PANDA_TASKS,
        type=int,
        help="images every N frames, plus every keyframe (default: 10)",
    )
    scope.add(parser, "--all-frames", owner=PANDA_TASKS, action="store_true", help="images at every frame")


def _environment(args: argparse.Namespace) -> EnvConfig:
    """The recording's EnvConfig; the Panda suite renders fast (no shadows) always."""
    fast = args.fast_render or suite_of(args.task).name == "panda"
    shadow = DEFAULT_SHADOW_SIZE if args.shadow_size is None else args.shadow_size
    return EnvConfig(
        args.task,
        control_hz=args.hz,
        cameras=None if args.cameras is None else tuple(args.cameras),
        image_size=args.image_size,
        physics=args.physics,
        render=RenderConfig.fast() if fast else RenderConfig(shadow_size=shadow),
    )


def _run_generate(args: argparse.Namespace) -> None:
    suite = suite_of(args.task).name
    args.scope.reject_others(args, {OWNER_OF_SUITE[suite]}, f"{args.task} is {SUITE_NAMES[suite]} task")
    env = _environment(args)
    episodes = DEFAULT_EPISODES[suite] if args.episodes is None else args.episodes
    out = args.out or Path("data") / f"{args.task}_{env.control_hz}hz"
    families.of_task(args.task).generate(args, env, episodes, out)


def _run_inspect(args: argparse.Namespace) -> None:
    from aloha_gpa.data import episode_files

    files = []
    for path in args.paths:
        files.extend(episode_files(path) if path.is_dir() else [path])
    by_family: dict[str, list[Path]] = {}
    for path in files:
        by_family.setdefault(families.of_episode_file(path).name, []).append(path)
    for name in ("keyframe", "chunk"):  # keyframe files first, as they always came
        if name in by_family:
            families.FAMILIES[name].inspect(by_family[name])


def _run_export_lerobot(args: argparse.Namespace) -> None:
    from aloha_gpa.data.lerobot.export import export_lerobot

    summary = export_lerobot(args.data, args.out)
    print(
        f"wrote {summary.episodes} episodes ({summary.frames} frames; videos of "
        f"{', '.join(summary.cameras)}) as a LeRobotDataset v3.0 to {summary.out}"
    )
