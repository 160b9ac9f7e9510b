"""``aloha-gpa generate``, ``inspect`` and ``export-lerobot``: recording demonstrations, reading
them, and writing them as a LeRobotDataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli.argtypes import HelpFormatter, image_size, size_text
from aloha_gpa.data import folders
from aloha_gpa.envs import SUITES, EnvConfig, RenderConfig, suite_of
from aloha_gpa.envs.config import DEFAULT_SHADOW_SIZE

ALOHA = SUITES["aloha"]
PANDA = SUITES["panda"]
ALL_TASKS = (*ALOHA.tasks, *PANDA.tasks)
ALL_CAMERAS = tuple(dict.fromkeys((*ALOHA.cameras, *PANDA.cameras)))
DEFAULT_EPISODES = {"aloha": 50, "panda": 100}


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
        type=image_size,
        metavar="HxW",
        help=f"frame size (default: ALOHA {size_text(ALOHA.default_image_size)}, "
        f"Panda {size_text(PANDA.default_image_size)})",
    )
    parser.add_argument(
        "--variations",
        nargs="+",
        default=["all"],
        metavar="V",
        help="Panda: variations to cycle through, or all",
    )
    parser.add_argument(
        "--image-every", type=int, default=10, help="Panda: images every N frames (plus every keyframe)"
    )
    parser.add_argument("--all-frames", action="store_true", help="Panda: images at every frame")
    parser.add_argument("--out", type=Path, help="output folder (default: data/<task>_<hz>hz)")
    parser.add_argument("--workers", type=int, default=1, help="recording processes")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--keep-failures", action="store_true", help="write failed episodes too")
    parser.add_argument(
        "--compression", choices=folders.COMPRESSIONS, default="lzf", help="image compression"
    )
    parser.add_argument("--fast-render", action="store_true", help="no shadows, no multisampling")
    parser.add_argument(
        "--shadow-size",
        type=int,
        default=DEFAULT_SHADOW_SIZE,
        metavar="N",
        help="shadow-map side in texels (the ALOHA scene's own is 4096: 1.5x slower, same look)",
    )
    parser.add_argument(
        "--physics",
        help=f"ALOHA physics profile, of {', '.join(ALOHA.physics_profiles)} (default: the first)",
    )
    parser.add_argument(
        "--noise", type=float, default=0.0, help="ALOHA: per-step xyz noise (m) of the script"
    )
    parser.set_defaults(run=_run_generate)


def _environment(args: argparse.Namespace) -> EnvConfig:
    """The recording's EnvConfig; the Panda suite renders fast (no shadows) by default."""
    fast = args.fast_render or suite_of(args.task).name == "panda"
    return EnvConfig(
        args.task,
        control_hz=args.hz,
        cameras=None if args.cameras is None else tuple(args.cameras),
        image_size=args.image_size,
        physics=args.physics,
        render=RenderConfig.fast() if fast else RenderConfig(shadow_size=args.shadow_size),
    )


def _run_generate(args: argparse.Namespace) -> None:
    from aloha_gpa.data.chunk.generate import GenerateConfig, generate

    try:
        env = _environment(args)
    except ValueError as error:
        raise SystemExit(f"aloha-gpa generate: {error}") from None
    episodes = DEFAULT_EPISODES[env.suite.name] if args.episodes is None else args.episodes
    out = args.out or Path("data") / f"{args.task}_{env.control_hz}hz"
    if env.suite.name == "panda":
        _generate_keyframes(args, env, episodes, out)
        return
    config = GenerateConfig(
        env=env,
        out=out,
        episodes=episodes,
        workers=args.workers,
        seed=args.seed,
        keep_failures=args.keep_failures,
        compression=args.compression,
        noise=args.noise,
    )
    manifest = generate(config)
    seeds = [e["seed"] for e in manifest["episodes"]]
    successes = sum(e["success"] for e in manifest["episodes"])
    size_mb = sum(p.stat().st_size for p in config.out.glob(folders.EPISODE_GLOB)) / 1e6
    print(f"wrote {len(seeds)} episodes to {config.out} ({successes} successful, {size_mb:.0f} MB)")
    print(f"seeds used: {seeds[0]}..{seeds[-1]}; failed seeds skipped: {manifest['failed_seeds'] or 'none'}")
    print(
        f"scripted success: {manifest['scripted_success_rate']:.0%} of {len(manifest['seeds_tried'])} tried"
    )
    print(f"manifest: {config.out / 'manifest.json'}")


def _generate_keyframes(args: argparse.Namespace, env: EnvConfig, episodes: int, out: Path) -> None:
    from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes

    ignored = [
        flag for flag, value in (("--keep-failures", args.keep_failures), ("--noise", args.noise)) if value
    ]
    if ignored:
        raise SystemExit(f"aloha-gpa generate: {', '.join(ignored)} apply to ALOHA tasks only")
    try:
        variations = None if args.variations == ["all"] else tuple(int(v) for v in args.variations)
    except ValueError:
        raise SystemExit(
            f"aloha-gpa generate: variations: expected 'all' or integers, got {args.variations}"
        ) from None
    try:
        config = KeyframeGenerateConfig(
            env=env,
            out=out,
            episodes=episodes,
            variations=variations,
            workers=args.workers,
            seed=args.seed,
            image_every=args.image_every,
            all_frames=args.all_frames,
            compression=args.compression,
        )
    except ValueError as error:
        raise SystemExit(f"aloha-gpa generate: {error}") from None
    manifest = generate_keyframes(config)
    size_mb = sum(p.stat().st_size for p in out.glob(folders.EPISODE_GLOB)) / 1e6
    keyframes = [e["keyframes"] for e in manifest["episodes"]]
    print(
        f"wrote {len(keyframes)} episodes to {out} ({size_mb:.0f} MB), variations {list(config.variations)}"
    )
    print(f"keyframes per episode: {min(keyframes)}..{max(keyframes)}")
    print(
        f"scripted success: {manifest['scripted_success_rate']:.0%} of {manifest['seeds_tried']} seeds tried"
    )
    print(f"took {manifest['timings']['total_s']:.0f} s; manifest: {out / 'manifest.json'}")


def _run_inspect(args: argparse.Namespace) -> None:
    from aloha_gpa.data import episode_files, summarize_episode
    from aloha_gpa.data.keyframe.episode import is_keyframe_file

    files = []
    for path in args.paths:
        files.extend(episode_files(path) if path.is_dir() else [path])
    keyframe_files = [path for path in files if is_keyframe_file(path)]
    if keyframe_files:
        _inspect_keyframe_files(keyframe_files)
    files = [path for path in files if path not in keyframe_files]
    if not files:
        return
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


def _inspect_keyframe_files(files: list[Path]) -> None:
    from aloha_gpa.data import EpisodeFormatError
    from aloha_gpa.data.keyframe.episode import read_keyframe_episode

    print(
        f"{'file':<20} {'task':<28} {'var':>4} {'seed':>6} {'frames':>6} {'images':>6} "
        f"{'success':<8} keyframes"
    )
    total = 0
    for path in files:
        try:
            episode = read_keyframe_episode(path)
        except EpisodeFormatError as error:
            raise SystemExit(f"aloha-gpa inspect: {error}") from None
        total += path.stat().st_size
        print(
            f"{path.name:<20} {episode.task:<28} {episode.variation:>4} {episode.seed:>6} {len(episode):>6} "
            f"{len(episode.image_steps):>6} {episode.success!s:<8} {episode.keyframe_steps.tolist()}"
        )
        print(f"{'':<20} {episode.descriptions[0]!r}")
    print(f"{len(files)} keyframe episodes, {total / 1e6:.1f} MB")


def _run_export_lerobot(args: argparse.Namespace) -> None:
    from aloha_gpa.data.lerobot.export import export_lerobot

    summary = export_lerobot(args.data, args.out)
    print(
        f"wrote {summary.episodes} episodes ({summary.frames} frames; videos of "
        f"{', '.join(summary.cameras)}) as a LeRobotDataset v3.0 to {summary.out}"
    )
