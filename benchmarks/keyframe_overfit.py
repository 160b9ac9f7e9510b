"""The overfit check: does a keyframe policy learn a handful of demos of one task?

Records ``--demos`` + 1 demos of ``--task`` (default ``meat_off_grill``: eight keyframes and a
pick; the run holds out a tenth of them, at least one, for its validation loss), trains
``--policy`` (default ``rvt2``) with ``--preset`` for ``--steps``, evaluates the last checkpoint,
and writes ``benchmarks/results/keyframe_overfit.json`` (one row per task, policy, budget and demo
count, stamped with the machine, the date, the commit measured and the training wall time; use one
``--root`` per demo count):

- offline, on every distinct training input (the training demos' (input, next keyframe) pairs),
  ``aloha_gpa.evaluation.keyframe.offline``: the share within 1 cm with the right gripper for the
  coarse point, the fine stage alone and the whole pipeline, and the rotation and flag
  accuracies, so a failure says which stage fails;
- online: success on the training scenes (each training demo's seed and variation) and on
  ``--episodes`` held-out scenes (seeds from 1000, the comparison's protocol).

Every stage resumes: the recording and the run continue where they stopped.

    python -m benchmarks.keyframe_overfit --root RUNS [--task meat_off_grill] [--policy rvt2]
        [--demos 10] [--steps 3000] [--episodes 25] [--view-resolution 96] [--lr 1e-3]

``--view-resolution`` and ``--lr`` make it a probe of the preset: the run folder and the row name
them.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from aloha_gpa.data.keyframe.episode import read_keyframe_episode
from aloha_gpa.envs import SUITES
from aloha_gpa.evaluation.keyframe.offline import offline_metrics, training_files
from aloha_gpa.evaluation.keyframe.rollout import evaluate_keyframes, run_episode
from aloha_gpa.evaluation.results import EVAL_SEED
from aloha_gpa.evaluation.stats import success_rate
from aloha_gpa.files import write_json
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES
from aloha_gpa.training.loading import load_policy
from aloha_gpa.training.trainer import load_run_config
from benchmarks.common import (
    FP32,
    RESULTS_DIR,
    code_commit,
    earlier_results,
    machine,
    merge_rows,
    require_trained,
    run_command,
    run_main,
    today,
    trained_step,
)
from benchmarks.keyframe_compare import read_curve


def record(root: Path, task: str, demos: int) -> None:
    """``aloha-gpa generate``: ``demos`` + 1 demos, a tenth of them for the validation loss (resumes)."""
    out = root / "data" / task
    argv = ["generate", "--task", task, "--episodes", str(demos + 1), "--out", str(out), "--fast-render"]
    run_command(argv, os.cpu_count() or 1, root / "logs" / "generate.log")


def run_name(args: argparse.Namespace) -> str:
    """``{policy}_{steps}``, with the probe's view size and learning rate where they are set."""
    resolution = f"_{args.view_resolution}px" if args.view_resolution else ""
    lr = f"_lr{args.lr:g}" if args.lr else ""
    return f"{args.policy}_{args.steps}{resolution}{lr}"


def train(root: Path, args: argparse.Namespace) -> Path:
    """Train (or resume) the run to ``--steps``."""
    name = run_name(args)
    run, log = root / "runs" / name, root / "logs" / f"train_{name}.log"
    done = trained_step(run)
    if done >= args.steps:
        return run
    threads = os.cpu_count() or 1
    if done > 0:
        run_command(["train", "--resume", str(run), "--steps", str(args.steps)], threads, log)
    else:
        argv = ["train", "--policy", args.policy, "--data", str(root / "data"), "--tasks", args.task]
        argv += ["--preset", args.preset, "--steps", str(args.steps), "--out", str(run), *FP32]
        if args.view_resolution:
            argv += ["--view-resolution", str(args.view_resolution)]
        if args.lr:
            argv += ["--lr", str(args.lr)]
        run_command(argv, threads, log)
    require_trained(run, args.steps)
    return run


def training_scenes(policy, info: dict[str, Any], task: str, files: list[Path]) -> dict[str, Any]:
    """Success on each training demo's scene (its seed and variation)."""
    from aloha_gpa.envs.panda.keyframe_env import KeyframeEnv

    recorded = info["env"]
    env = KeyframeEnv(
        task, cameras=policy.config.cameras, image_size=recorded.image_size, render=recorded.render
    )
    records = []
    for index, path in enumerate(tqdm(files, desc="training scenes", unit="episode")):
        episode = read_keyframe_episode(path)
        records.append(
            run_episode(policy, env, task=task, index=index, seed=episode.seed, variation=episode.variation)
        )
    env.close()
    failures = [record.failure for record in records]
    return {**success_rate(sum(r.success for r in records), len(records)), "failures": failures}


def evaluate(root: Path, run: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The offline metrics, the training scenes and the held-out scenes of the last checkpoint."""
    policy, info = load_policy(run / "checkpoints" / "last")
    files = training_files(run)
    held_out = evaluate_keyframes(
        policy,
        info,
        tasks=[args.task],
        episodes=args.episodes,
        seed=EVAL_SEED,
        journal=root / "evals" / f"{run.name}_{args.episodes}ep.jsonl",
    )
    config = load_run_config(run)
    return {
        "task": args.task,
        "policy": args.policy,
        "preset": args.preset,
        "steps": info["step"],
        "batch_size": config.batch_size,
        "lr": config.lr,
        "bf16": config.bf16,
        "view_resolution": config.model.resolution,
        "training_demos": len(files),
        "train_seconds": read_curve(run)["seconds"],
        "offline": offline_metrics(policy, files),
        "training_scenes": training_scenes(policy, info, args.task, files),
        "held_out": held_out.summary()["tasks"][args.task],
        "machine": machine(),
        "date": today(),
        "commit": code_commit(),
    }


ROW_KEY = ("task", "policy", "steps", "training_demos", "view_resolution", "lr")
"""What names a row: a rerun of the same probe replaces it."""


def store_row(path: Path, row: dict[str, Any]) -> None:
    """Write ``row`` into the results file at ``path``, in place of an earlier row of its probe."""
    earlier = earlier_results(path, {}) or {"rows": []}
    rows = merge_rows(earlier["rows"], [row], key=lambda r: tuple(r[k] for k in ROW_KEY))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, {"rows": rows})


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--root", type=Path, required=True, help="folder for the data, the run and its evaluation"
    )
    parser.add_argument("--task", default="meat_off_grill", choices=SUITES["panda"].tasks)
    parser.add_argument(
        "--policy", default="rvt2", choices=[p for p in KEYFRAME_POLICY_NAMES if "gpa" not in p]
    )
    parser.add_argument("--demos", type=int, default=10, help="demos recorded besides one (default: 10)")
    parser.add_argument("--preset", default="cpu", help="training preset (default: cpu)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps (default: 3000)")
    parser.add_argument("--episodes", type=int, default=25, help="held-out episodes (default: 25)")
    parser.add_argument(
        "--view-resolution", type=int, metavar="PX", help="virtual view side (default: the preset's)"
    )
    parser.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, help="where keyframe_overfit.json goes")
    args = parser.parse_args(argv)
    torch.set_num_threads(os.cpu_count() or 1)
    record(args.root, args.task, args.demos)
    run = train(args.root, args)
    row = evaluate(args.root, run, args)
    store_row(args.results / "keyframe_overfit.json", row)
    offline, scenes, held = row["offline"], row["training_scenes"], row["held_out"]
    print(
        f"{args.policy} on {args.task}, {row['steps']} steps ({row['train_seconds'] / 60:.0f} min): "
        f"training scenes {scenes['successes']}/{scenes['episodes']}, "
        f"held-out {held['successes']}/{held['episodes']}; within 1 cm: "
        f"coarse {offline['coarse_within_1cm']:.0%}, fine alone {offline['fine_within_1cm']:.0%}, "
        f"pipeline {offline['pipeline_within_1cm']:.0%}; coarse in the fine stage's reach "
        f"{offline['coarse_in_zoom_reach']:.0%}, fine there {offline['fine_noisy_within_1cm']:.0%}; "
        f"rotation {offline['rotation_within_1_bin']:.0%}, "
        f"gripper {offline['gripper_accuracy']:.0%}"
    )
    return row


if __name__ == "__main__":
    run_main(main)
