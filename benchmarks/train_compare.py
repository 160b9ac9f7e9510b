"""Train policies with one preset, budget and seed on one data folder, evaluate each the same way.

For each policy: ``aloha-gpa train`` (the ``gpa_*`` ones on a detector from ``aloha-gpa
pretrain-grasp``, trained once and shared), then ``evaluate`` on ``--episodes`` episodes from
seed 1000 at the data's rate, cameras, image size and render quality. A finished run (its
``last`` checkpoint at ``--steps``) is not retrained, an interrupted one resumes, and a finished
evaluation of the same step and episodes is reused.
Prints a table; writes ``benchmarks/results/train_compare_<task>_<hz>hz.json`` and a PNG with
every run's loss curves.

    python benchmarks/train_compare.py --data DIR --runs RUNS [--policies act gpa_ram]
        [--preset cpu] [--steps 2500] [--episodes 50] [--envs 1]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from aloha_gpa.cli import main as cli
from aloha_gpa.data import read_recording
from aloha_gpa.evaluation import EvalConfig, evaluate
from aloha_gpa.files import write_json
from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.training import load_policy
from aloha_gpa.training.plots import plot_loss_curves, read_metrics
from common import RESULTS_DIR, machine, write_result

EVAL_SEED = 1000


def run_cli(argv: list[str]) -> None:
    if cli(argv) != 0:
        raise SystemExit(f"failed: aloha-gpa {' '.join(argv)}")


def finished(run: Path, steps: int) -> bool:
    trainer = run / "checkpoints" / "last" / "trainer.json"
    return trainer.is_file() and json.loads(trainer.read_text())["step"] >= steps


def train_policy(name: str, args: argparse.Namespace, grasp: Path) -> Path:
    run = args.runs / name
    if finished(run, args.steps):
        print(f"{name}: finished run found in {run}, not retrained")
        return run
    if (run / "checkpoints" / "last").is_dir():
        run_cli(["train", "--resume", str(run), "--steps", str(args.steps)])
        return run
    argv = ["train", "--policy", name, "--data", str(args.data), "--preset", args.preset]
    argv += ["--steps", str(args.steps), "--seed", str(args.seed), "--out", str(run)]
    if name.startswith("gpa_"):
        if not (grasp / "model.safetensors").is_file():
            run_cli(
                ["pretrain-grasp", "--data", str(args.data), "--preset", args.preset, "--out", str(grasp)]
            )
        argv += ["--grasp-checkpoint", str(grasp)]
    run_cli(argv)
    return run


def training_seconds(run: Path) -> float:
    """Wall time of the training loop, from the last metrics record (includes validation)."""
    return max(r.get("time_s", 0.0) for r in read_metrics(run / "metrics.jsonl"))


def evaluation(run: Path, args: argparse.Namespace) -> tuple[dict, float]:
    """Evaluate the run's last checkpoint (or reuse ``RUN/eval/eval_info.json`` of the same
    episodes and step); returns the summary and the minutes it took."""
    saved = run / "eval" / "eval_info.json"
    if saved.is_file():
        previous = json.loads(saved.read_text())
        same = previous["config"]["episodes"] == args.episodes and previous.get("step") == args.steps
        if same and previous["config"]["seed"] == EVAL_SEED:
            print(f"{run.name}: evaluation of step {args.steps} found in {saved}, reused")
            return previous["summary"], previous["minutes"]
    policy, info = load_policy(run / "checkpoints" / "last")
    config = EvalConfig.from_training_info(info, episodes=args.episodes, num_envs=args.envs, seed=EVAL_SEED)
    started = time.perf_counter()
    with torch.inference_mode():
        result = evaluate(policy, config)
    minutes = (time.perf_counter() - started) / 60
    path = result.write(run / "eval")
    write_json(path, {**json.loads(path.read_text()), "step": info["step"], "minutes": minutes})
    print(result.format_table(), flush=True)
    return result.summary(), minutes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--runs", type=Path, required=True, help="folder for the run folders")
    parser.add_argument("--policies", nargs="+", choices=POLICY_NAMES, default=["act", "gpa_ram"])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=2500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--envs", type=int, default=1)
    args = parser.parse_args()
    recording = read_recording(args.data)
    env = recording.env
    grasp = args.runs / "grasp"
    rows = []
    for name in args.policies:
        run = train_policy(name, args, grasp)
        summary, eval_minutes = evaluation(run, args)
        rows.append(
            {
                "policy": name,
                "steps": args.steps,
                "train_minutes": training_seconds(run) / 60,
                "eval_minutes": eval_minutes,
                "best_val_loss": json.loads((run / "checkpoints" / "last" / "trainer.json").read_text())[
                    "best_val_loss"
                ],
                "summary": summary,
            }
        )
    stage_names = list(rows[0]["summary"]["stages"])
    print(f"\n{env.task} {env.control_hz} Hz, {recording.episodes} demos, preset {args.preset}, "
          f"{args.steps} steps, {args.episodes} eval episodes (seeds 1000..)")  # fmt: skip
    header = f"{'policy':<8} {'train min':>9} {'best val':>8} " + " ".join(f"{s:>14}" for s in stage_names)
    print(header + f" {'strict':>14}")
    for row in rows:
        stages = row["summary"]["stages"]
        cells = [
            f"{stages[s]['successes']:>3}/{args.episodes} {stages[s]['rate']:>6.0%}" for s in stage_names
        ]
        strict = row["summary"]["strict_success"]
        print(
            f"{row['policy']:<8} {row['train_minutes']:>9.1f} {row['best_val_loss']:>8.3f} "
            + " ".join(f"{c:>14}" for c in cells)
            + f" {strict['successes']:>3}/{args.episodes} {strict['rate']:>6.0%}"
        )
    name = f"train_compare_{env.task}_{env.control_hz}hz"
    curves = {row["policy"]: args.runs / row["policy"] / "metrics.jsonl" for row in rows}
    plot = plot_loss_curves(curves, RESULTS_DIR / f"{name}.png")
    info = machine()
    payload = {
        "machine": info,
        "recording": recording.to_dict(),
        "preset": args.preset,
        "steps": args.steps,
        "rows": rows,
    }
    print(f"machine: {info['cpu']}, {info['cores']} cores; wrote {write_result(name, payload)} and {plot}")


if __name__ == "__main__":
    main()
