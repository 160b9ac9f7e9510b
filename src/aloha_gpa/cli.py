"""The ``aloha-gpa`` command: each subcommand parses its arguments and calls one library function."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from aloha_gpa import envs
from aloha_gpa.constants import CAMERAS
from aloha_gpa.data import schema
from aloha_gpa.data.episode import EpisodeFormatError


def _image_size(text: str) -> tuple[int, int]:
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 480x640, got {text!r}") from None
    return height, width


def _add_generate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("generate", help="record scripted demonstrations to HDF5")
    parser.add_argument("--task", required=True, choices=envs.ALL_TASKS)
    parser.add_argument("--episodes", type=int, default=50, help="episodes to write (default 50)")
    parser.add_argument("--hz", type=int, default=50, choices=(50, 100), help="control rate")
    parser.add_argument("--cameras", nargs="+", default=["top"], choices=CAMERAS, metavar="CAMERA")
    parser.add_argument("--image-size", type=_image_size, default=(480, 640), help="HxW, default 480x640")
    parser.add_argument("--out", type=Path, help="output folder (default data/<task>_<hz>hz)")
    parser.add_argument("--workers", type=int, default=1, help="recording processes")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--keep-failures", action="store_true", help="write failed episodes too")
    parser.add_argument("--compression", choices=schema.COMPRESSIONS, default="lzf")
    parser.add_argument("--fast-render", action="store_true", help="no shadows, no multisampling")
    parser.add_argument("--physics", choices=list(envs.PROFILES), default="act2023")
    parser.add_argument("--noise", type=float, default=0.0, help="per-step xyz noise (m) of the script")
    parser.set_defaults(run=_run_generate)


def _run_generate(args: argparse.Namespace) -> None:
    from aloha_gpa.data.generate import GenerateConfig, generate

    config = GenerateConfig(
        task=args.task,
        out=args.out or Path("data") / f"{args.task}_{args.hz}hz",
        episodes=args.episodes,
        control_hz=args.hz,
        cameras=tuple(args.cameras),
        image_size=args.image_size,
        workers=args.workers,
        seed=args.seed,
        keep_failures=args.keep_failures,
        compression=args.compression,
        fast_render=args.fast_render,
        physics=args.physics,
        noise=args.noise,
    )
    manifest = generate(config)
    seeds = [e["seed"] for e in manifest["episodes"]]
    successes = sum(e["success"] for e in manifest["episodes"])
    size_mb = sum(p.stat().st_size for p in config.out.glob("episode_*.hdf5")) / 1e6
    print(f"wrote {len(seeds)} episodes to {config.out} ({successes} successful, {size_mb:.0f} MB)")
    print(f"seeds used: {seeds[0]}..{seeds[-1]}; failed seeds skipped: {manifest['failed_seeds'] or 'none'}")
    print(
        f"scripted success: {manifest['scripted_success_rate']:.0%} of {len(manifest['seeds_tried'])} tried"
    )
    print(f"manifest: {config.out / 'manifest.json'}")


def _add_inspect(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("inspect", help="summarise episode files or folders")
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH")
    parser.set_defaults(run=_run_inspect)


def _run_inspect(args: argparse.Namespace) -> None:
    from aloha_gpa.data.episode import summarize_episode

    files = []
    for path in args.paths:
        found = sorted(path.glob("episode_*.hdf5")) if path.is_dir() else [path]
        if path.is_dir() and not found:
            raise EpisodeFormatError(f"{path}: no episode_*.hdf5 files in this folder")
        files.extend(found)
    header = f"{'file':<24} {'task':<14} {'Hz':>4} {'steps':>6} {'cameras':<16} {'image':>9} "
    print(header + f"{'seed':>5} {'physics':<8} {'success':<8} {'max r':>5}  grasp steps (left; right)")
    successes, total_bytes = 0, 0
    for path in files:
        summary = summarize_episode(path)
        total_bytes += path.stat().st_size
        info = summary.info
        image = "x".join(map(str, summary.image_size)) if summary.image_size else "-"
        cameras = ",".join(summary.cameras) or "-"
        if info is None:  # an ACT file: only ACT's keys
            print(f"{path.name:<24} {'(ACT file)':<14} {'-':>4} {summary.length:>6} {cameras:<16} {image:>9}")
            continue
        successes += info.success
        grasps = "; ".join(",".join(map(str, info.grasp_steps[arm])) or "-" for arm in ("left", "right"))
        print(
            f"{path.name:<24} {info.task:<14} {info.control_hz:>4} {summary.length:>6} {cameras:<16} "
            f"{image:>9} {info.seed:>5} {info.physics:<8} {info.success!s:<8} {info.max_reward:>5}  {grasps}"
        )
    print(f"{len(files)} episodes, {successes} successful, {total_bytes / 1e6:.1f} MB")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``aloha-gpa``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="aloha-gpa", description=__doc__)
    commands = parser.add_subparsers(required=True, metavar="COMMAND")
    _add_generate(commands)
    _add_inspect(commands)
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except (ValueError, RuntimeError) as error:  # EpisodeFormatError is a ValueError
        print(f"aloha-gpa: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("aloha-gpa: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
