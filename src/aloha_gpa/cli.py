"""The ``aloha-gpa`` command: each subcommand parses its arguments and calls one library function."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from aloha_gpa import envs
from aloha_gpa.argtypes import image_size
from aloha_gpa.constants import CAMERAS
from aloha_gpa.data import schema
from aloha_gpa.data.episode import EpisodeFormatError
from aloha_gpa.training.commands import add_commands as add_training_commands


def _add_generate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("generate", help="record scripted demonstrations to HDF5")
    parser.add_argument("--task", required=True, choices=envs.ALL_TASKS)
    parser.add_argument("--episodes", type=int, default=50, help="episodes to write (default 50)")
    parser.add_argument("--hz", type=int, default=50, choices=(50, 100), help="control rate")
    parser.add_argument("--cameras", nargs="+", default=["top"], choices=CAMERAS, metavar="CAMERA")
    parser.add_argument("--image-size", type=image_size, default=(480, 640), help="HxW, default 480x640")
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


def _add_view(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("view", help="show an episode file in the rerun viewer")
    parser.add_argument("episode", type=Path, metavar="EPISODE.hdf5")
    parser.add_argument("--save", type=Path, metavar="OUT.rrd", help="write a recording instead (headless)")
    parser.set_defaults(run=_run_view)


def _run_view(args: argparse.Namespace) -> None:
    from aloha_gpa.viz import save_episode_recording, view_episode

    if args.save is None:
        view_episode(args.episode)
    else:
        print(f"wrote {save_episode_recording(args.episode, args.save)}")


def _add_eval(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("eval", help="evaluate a trained policy (or the scripted demos) in sim")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", type=Path, metavar="RUN", help="run or checkpoint folder")
    source.add_argument("--oracle", action="store_true", help="replay the scripted demos (needs --task)")
    parser.add_argument("--task", choices=envs.ALL_TASKS, help="task of --oracle")
    parser.add_argument("--episodes", type=int, default=50, help="episodes (default 50)")
    parser.add_argument("--hz", type=int, choices=(50, 100), help="control rate (checkpoint's / 50)")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the first episode (default 1000)")
    parser.add_argument("--envs", type=int, default=1, help="environments stepped in parallel (default 1)")
    parser.add_argument("--temporal-ensemble", type=float, metavar="M", help="ACT's ensembling coefficient")
    parser.add_argument("--rerun", type=Path, metavar="OUT.rrd", help="record every step (needs --envs 1)")
    parser.add_argument("--video", type=Path, metavar="DIR", help="one mp4 per episode of the first camera")
    parser.add_argument("--out", type=Path, metavar="DIR", help="folder of eval_info.json")
    parser.add_argument("--fast-render", action="store_true", help="no shadows, no multisampling")
    parser.set_defaults(run=_run_eval)


def _run_eval(args: argparse.Namespace) -> None:
    from aloha_gpa.evaluation import EvalConfig, ScriptedOracle, evaluate

    settings = {
        "episodes": args.episodes,
        "seed": args.seed,
        "envs": args.envs,
        "temporal_ensemble": args.temporal_ensemble,
    }
    if args.oracle:
        if args.task is None:
            raise ValueError("--oracle needs --task")
        if args.temporal_ensemble is not None:
            raise ValueError("--temporal-ensemble applies to --checkpoint only")
        cameras = ("top",) if args.video or args.rerun else ()  # render only what gets written
        config = EvalConfig(
            args.task, control_hz=args.hz or 50, cameras=cameras, fast_render=args.fast_render, **settings
        )
        policy = ScriptedOracle(config.task, config.control_hz, config.physics, config.seeds)
        name = f"oracle_{config.task}"
    else:
        import torch

        from aloha_gpa.training.checkpoint import load_policy

        policy, info = load_policy(args.checkpoint, temporal_ensemble=args.temporal_ensemble)
        if args.task is not None and args.task != info["task"]:
            raise ValueError(f"--task: the checkpoint was trained on {info['task']}, not {args.task}")
        if args.hz is not None and args.hz != info["control_hz"]:
            print(f"note: evaluating at {args.hz} Hz a policy trained on {info['control_hz']} Hz data")
        if args.fast_render and not info["fast_render"]:
            print("note: --fast-render: the training images had shadows and multisampling")
        config = EvalConfig.from_training_info(
            info,
            control_hz=args.hz or info["control_hz"],
            fast_render=bool(info["fast_render"]) or args.fast_render,
            **settings,
        )
        policy.to("cuda" if torch.cuda.is_available() else "cpu")
        name = args.checkpoint.resolve().name
    if args.rerun is None:
        result = evaluate(policy, config, video_dir=args.video)
    else:
        from aloha_gpa.viz import RolloutLogger

        with RolloutLogger(args.rerun) as logger:
            result = evaluate(policy, config, logger=logger, video_dir=args.video)
    path = result.write(args.out or Path("outputs") / "eval" / f"{name}_{config.control_hz}hz")
    print(result.format_table())
    print(f"eval_info.json: {path}")
    if args.rerun is not None:
        print(f"recording: {args.rerun}")
    if args.video is not None:
        print(f"videos: {args.video} (episode_000.mp4 ...)")


def _add_fps(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("fps", help="batch-1 inference speed of the policies on this device")
    parser.add_argument("--policies", nargs="+", default=["act", "ram", "gpa_act", "gpa_ram"], metavar="NAME")
    parser.add_argument("--cameras", type=int, nargs="+", default=[1], help="camera counts (1..4)")
    parser.add_argument("--image-size", type=image_size, default=(480, 640), help="HxW, default 480x640")
    parser.add_argument("--precision", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"])
    parser.add_argument("--preset", choices=("paper", "cpu"), default="paper", help="model size")
    parser.add_argument("--ram-mixer", choices=("mamba", "mamba2"), default="mamba")
    parser.add_argument("--iterations", type=int, default=10, help="timed calls per policy")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    parser.set_defaults(run=_run_fps)


def _run_fps(args: argparse.Namespace) -> None:
    import torch

    from aloha_gpa.fps import fps_rows, matmul_peak
    from aloha_gpa.models import POLICY_NAMES
    from aloha_gpa.training.config import preset_model

    unknown = [name for name in args.policies if name not in POLICY_NAMES]
    if unknown:
        raise ValueError(f"--policies: unknown {unknown}; allowed: {list(POLICY_NAMES)}")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    act = preset_model(args.preset)
    print(
        f"{device}, {torch.get_num_threads()} threads, batch 1, {args.preset}-size model, "
        f"{args.image_size[0]}x{args.image_size[1]} images, a fresh chunk per call"
    )
    if device == "cpu":
        peak = {
            p: matmul_peak(torch.float32 if p == "fp32" else torch.bfloat16) / 1e9 for p in args.precision
        }
        print("matmul peak: " + ", ".join(f"{p} {v:.0f} GFLOP/s" for p, v in peak.items()))
    fps_rows(
        args.policies,
        cameras=args.cameras,
        image_size=args.image_size,
        precisions=args.precision,
        act=act,
        ram_mixer=args.ram_mixer,
        iterations=args.iterations,
        device=device,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``aloha-gpa``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="aloha-gpa", description=__doc__)
    commands = parser.add_subparsers(required=True, metavar="COMMAND")
    _add_generate(commands)
    _add_inspect(commands)
    add_training_commands(commands)
    _add_view(commands)
    _add_eval(commands)
    _add_fps(commands)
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
