"""``aloha-gpa eval``: a trained policy (or the scripted demos) in simulation: ALOHA per-stage rates,
Panda keyframe policies per task."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from aloha_gpa.cli.argtypes import HelpFormatter
from aloha_gpa.envs import SUITES, EnvConfig, RenderConfig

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
        help="task of --oracle (default: the checkpoint's); a Panda task replays its demos' keyframes",
    )
    parser.add_argument(
        "--tasks",
        nargs="+",
        metavar="TASK",
        help="keyframe checkpoints: Panda tasks to evaluate, or all (default: all the checkpoint's)",
    )
    parser.add_argument("--episodes", type=int, default=50, help="episodes (keyframe policies: per task)")
    parser.add_argument(
        "--hz",
        type=int,
        choices=ALOHA.control_rates,
        help=f"control rate (default: the checkpoint's; {ALOHA.control_rates[0]} for --oracle)",
    )
    parser.add_argument("--seed", type=int, default=1000, help="seed of the first episode")
    parser.add_argument(
        "--envs",
        type=int,
        default=1,
        dest="num_envs",
        help="environments stepped in parallel (processes when > 1)",
    )
    parser.add_argument(
        "--temporal-ensemble",
        type=float,
        metavar="M",
        help="ACT's ensembling coefficient, e.g. 0.01 (default: off, the action queue)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="chunked-action policies: infer with the network compiled by torch.compile (the first "
        "chunk compiles; worth it for paper-size models)",
    )
    _add_output_options(parser)
    parser.set_defaults(run=_run_eval)


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    """Where an evaluation's records go: rerun recording, videos, eval_info.json; the render look."""
    parser.add_argument(
        "--rerun",
        type=Path,
        metavar="OUT.rrd",
        help="record every step (needs --envs 1; default: no recording)",
    )
    parser.add_argument(
        "--video",
        type=Path,
        metavar="DIR",
        help="one mp4 per episode of the first camera (default: no videos)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="folder of eval_info.json and of episodes.jsonl, the finished episodes: a rerun with the "
        "same --out runs only the missing ones (default: outputs/eval/<run>_<hz>hz)",
    )
    parser.add_argument("--fast-render", action="store_true", help="no shadows, no multisampling")


def _oracle(args: argparse.Namespace, settings: dict[str, Any]) -> tuple[Any, Any, str, dict]:
    from aloha_gpa.evaluation import EvalConfig, ScriptedOracle

    if args.task is None:
        raise ValueError("--oracle needs --task")
    if args.temporal_ensemble is not None or args.compile:
        raise ValueError("--temporal-ensemble and --compile apply to --checkpoint only")
    env = EnvConfig(
        args.task,
        control_hz=args.hz,
        cameras=ALOHA.default_cameras if args.video or args.rerun else (),  # render only what is written
        render=RenderConfig.fast() if args.fast_render else RenderConfig(),
    )
    config = EvalConfig(env, **settings)
    return ScriptedOracle(env, config.seeds), config, f"oracle_{env.task}", {"oracle": env.task}


def _trained(args: argparse.Namespace, settings: dict[str, Any]) -> tuple[Any, Any, str, dict]:
    import torch

    from aloha_gpa.evaluation import EvalConfig
    from aloha_gpa.training.loading import load_policy

    policy, info = load_policy(
        args.checkpoint, temporal_ensemble=args.temporal_ensemble, compile=args.compile
    )
    if info["family"] == "keyframe":
        return policy, info, "keyframe", {}
    if args.tasks is not None:
        raise ValueError(
            f"--tasks: applies to keyframe policies; {args.checkpoint} holds the chunked-action policy "
            f"{info['policy']} trained on {info['env'].task} (use --task)"
        )
    env: EnvConfig = info["env"]
    if args.task is not None and args.task != env.task:
        raise ValueError(f"--task: the checkpoint was trained on {env.task}, not {args.task}")
    if args.hz is not None and args.hz != env.control_hz:
        print(f"note: evaluating at {args.hz} Hz a policy trained on {env.control_hz} Hz data")
        env = env.replace(control_hz=args.hz)
    if args.fast_render and not env.render.is_fast:
        print("note: --fast-render: the training images had shadows and multisampling")
        env = env.replace(render=RenderConfig.fast())
    config = EvalConfig.from_training_info(info, env=env.replace(cameras=info["cameras"]), **settings)
    policy.to("cuda" if torch.cuda.is_available() else "cpu")
    source = {key: info[key] for key in ("policy", "checkpoint", "step")}
    source["checkpoint"] = str(Path(source["checkpoint"]).resolve())
    return policy, config, args.checkpoint.resolve().name, {**source, "compile": args.compile}


def _keyframe_oracle(args: argparse.Namespace) -> None:
    from aloha_gpa.evaluation.keyframe.oracle import keyframe_oracle

    flags = {"--hz": args.hz, "--envs": args.num_envs != 1, "--rerun": args.rerun, "--video": args.video}
    ignored = [flag for flag, value in flags.items() if value]
    if ignored:
        raise SystemExit(f"aloha-gpa eval: {', '.join(ignored)} apply to ALOHA tasks only")
    result = keyframe_oracle(args.task, episodes=args.episodes, seed=args.seed)
    path = result.write(args.out or Path("outputs") / "eval" / f"oracle_{args.task}")
    print(result.format_table())
    print(f"eval_info.json: {path}")


def _keyframe_tasks(args: argparse.Namespace, trained: tuple[str, ...]) -> list[str]:
    if args.tasks is None or args.tasks == ["all"]:
        return list(trained)
    unknown = [task for task in args.tasks if task not in PANDA.tasks]
    if unknown:
        raise ValueError(f"--tasks: unknown Panda task(s) {unknown}; allowed: {list(PANDA.tasks)} or all")
    untrained = [task for task in args.tasks if task not in trained]
    if untrained:
        raise ValueError(f"--tasks: {untrained} not trained on; the checkpoint knows {list(trained)}")
    return list(args.tasks)


def _keyframe_policy(args: argparse.Namespace, policy, info: dict) -> None:
    import torch

    from aloha_gpa.evaluation.journal import JOURNAL_FILE
    from aloha_gpa.evaluation.keyframe.rollout import evaluate_keyframes

    flags = {"--task": args.task, "--hz": args.hz, "--envs": args.num_envs != 1, "--video": args.video}
    flags["--fast-render"] = args.fast_render
    ignored = [flag for flag, value in flags.items() if value]
    if ignored:
        raise ValueError(f"{', '.join(ignored)}: not for a keyframe policy ({info['policy']}); use --tasks")
    tasks = _keyframe_tasks(args, info["tasks"])
    policy.to("cuda" if torch.cuda.is_available() else "cpu")
    settings = {"tasks": tasks, "episodes": args.episodes, "seed": args.seed}
    out = args.out or Path("outputs") / "eval" / args.checkpoint.resolve().name
    if args.rerun is None:
        result = evaluate_keyframes(policy, info, journal=out / JOURNAL_FILE, **settings)
    else:
        from aloha_gpa.viz.keyframe import KeyframeRolloutLogger

        # A recording holds every episode, so an evaluation with --rerun starts afresh.
        with KeyframeRolloutLogger(args.rerun, policy) as logger:
            result = evaluate_keyframes(policy, info, logger=logger, **settings)
    path = result.write(out)
    print(result.format_table())
    print(f"eval_info.json: {path}")
    if args.rerun is not None:
        print(f"recording: {args.rerun}")


def _run_eval(args: argparse.Namespace) -> None:
    from aloha_gpa.evaluation import evaluate
    from aloha_gpa.evaluation.journal import JOURNAL_FILE

    if args.oracle and args.task in PANDA.tasks:
        _keyframe_oracle(args)
        return
    if args.oracle and args.tasks is not None:
        raise ValueError("--tasks: applies to keyframe checkpoints; --oracle takes --task")

    settings = {
        "episodes": args.episodes,
        "seed": args.seed,
        "num_envs": args.num_envs,
        "temporal_ensemble": args.temporal_ensemble,
    }
    policy, config, name, source = (_oracle if args.oracle else _trained)(args, settings)
    if name == "keyframe":
        _keyframe_policy(args, policy, config)
        return
    out = args.out or Path("outputs") / "eval" / f"{name}_{config.env.control_hz}hz"
    if args.rerun is None and args.video is None:
        result = evaluate(policy, config, journal=out / JOURNAL_FILE, source=source)
    elif args.rerun is None:  # videos (and a recording) hold every episode: they start afresh
        result = evaluate(policy, config, video_dir=args.video)
    else:
        from aloha_gpa.viz import RolloutLogger

        with RolloutLogger(args.rerun) as logger:
            result = evaluate(policy, config, logger=logger, video_dir=args.video)
    path = result.write(out)
    print(result.format_table())
    print(f"eval_info.json: {path}")
    if args.rerun is not None:
        print(f"recording: {args.rerun}")
    if args.video is not None:
        print(f"videos: {args.video} (episode_000.mp4 ...)")
