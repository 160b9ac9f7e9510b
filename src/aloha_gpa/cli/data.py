"""``aloha-gpa generate`` and ``aloha-gpa inspect``: recording demonstrations and reading them."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli.argtypes import HelpFormatter, image_size, size_text
from aloha_gpa.data import schema
from aloha_gpa.envs import SUITES, EnvConfig, RenderConfig

ALOHA = SUITES["aloha"]


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``generate`` and ``inspect``."""
    parser = commands.add_parser(
        "generate", help="record scripted demonstrations to HDF5", formatter_class=HelpFormatter
    )
    parser.add_argument("--task", required=True, choices=ALOHA.tasks, help="task to record (required)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes to write")
    parser.add_argument(
        "--hz", type=int, default=ALOHA.control_rates[0], choices=ALOHA.control_rates, help="control rate"
    )
    parser.add_argument(
        "--cameras",
        nargs="+",
        default=list(ALOHA.default_cameras),
        choices=ALOHA.cameras,
        metavar="CAMERA",
        help=f"cameras to record, of {', '.join(ALOHA.cameras)}",
    )
    parser.add_argument(
        "--image-size",
        type=image_size,
        default=ALOHA.default_image_size,
        metavar="HxW",
        help=f"frame size (default: {size_text(ALOHA.default_image_size)})",
    )
    parser.add_argument("--out", type=Path, help="output folder (default: data/<task>_<hz>hz)")
    parser.add_argument("--workers", type=int, default=1, help="recording processes")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--keep-failures", action="store_true", help="write failed episodes too")
    parser.add_argument("--compression", choices=schema.COMPRESSIONS, default="lzf", help="image compression")
    parser.add_argument("--fast-render", action="store_true", help="no shadows, no multisampling")
    parser.add_argument(
        "--physics", choices=ALOHA.physics_profiles, default=ALOHA.physics_profiles[0], help="physics profile"
    )
    parser.add_argument("--noise", type=float, default=0.0, help="per-step xyz noise (m) of the script")
    parser.set_defaults(run=_run_generate)

    parser = commands.add_parser(
        "inspect", help="summarise episode files or folders", formatter_class=HelpFormatter
    )
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH", help="episode files or data folders")
    parser.set_defaults(run=_run_inspect)


def _run_generate(args: argparse.Namespace) -> None:
    from aloha_gpa.data.generate import GenerateConfig, generate

    env = EnvConfig(
        args.task,
        control_hz=args.hz,
        cameras=tuple(args.cameras),
        image_size=args.image_size,
        physics=args.physics,
        render=RenderConfig.fast() if args.fast_render else RenderConfig(),
    )
    config = GenerateConfig(
        env=env,
        out=args.out or Path("data") / f"{args.task}_{args.hz}hz",
        episodes=args.episodes,
        workers=args.workers,
        seed=args.seed,
        keep_failures=args.keep_failures,
        compression=args.compression,
        noise=args.noise,
    )
    manifest = generate(config)
    seeds = [e["seed"] for e in manifest["episodes"]]
    successes = sum(e["success"] for e in manifest["episodes"])
    size_mb = sum(p.stat().st_size for p in config.out.glob(schema.EPISODE_GLOB)) / 1e6
    print(f"wrote {len(seeds)} episodes to {config.out} ({successes} successful, {size_mb:.0f} MB)")
    print(f"seeds used: {seeds[0]}..{seeds[-1]}; failed seeds skipped: {manifest['failed_seeds'] or 'none'}")
    print(
        f"scripted success: {manifest['scripted_success_rate']:.0%} of {len(manifest['seeds_tried'])} tried"
    )
    print(f"manifest: {config.out / 'manifest.json'}")


def _run_inspect(args: argparse.Namespace) -> None:
    from aloha_gpa.data import episode_files, summarize_episode

    files = []
    for path in args.paths:
        files.extend(episode_files(path) if path.is_dir() else [path])
    header = f"{'file':<24} {'task':<14} {'Hz':>4} {'steps':>6} {'cameras':<16} {'image':>9} "
    print(header + f"{'seed':>5} {'physics':<8} {'success':<8} {'stage':>5}  grasp steps (left; right)")
    successes, total_bytes = 0, 0
    for path in files:
        summary = summarize_episode(path)
        total_bytes += path.stat().st_size
        info = summary.info
        image = size_text(summary.image_size) if summary.image_size else "-"
        cameras = ",".join(summary.cameras) or "-"
        if info is None:  # an ACT file: only ACT's keys
            print(f"{path.name:<24} {'(ACT file)':<14} {'-':>4} {summary.length:>6} {cameras:<16} {image:>9}")
            continue
        successes += info.success
        grasps = "; ".join(",".join(map(str, info.grasp_steps[arm])) or "-" for arm in ("left", "right"))
        print(
            f"{path.name:<24} {info.task:<14} {info.control_hz:>4} {summary.length:>6} {cameras:<16} "
            f"{image:>9} {info.seed:>5} {info.physics:<8} {info.success!s:<8} {info.max_stage:>5}  {grasps}"
        )
    print(f"{len(files)} episodes, {successes} successful, {total_bytes / 1e6:.1f} MB")
