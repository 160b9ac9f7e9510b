"""The keyframe comparison: ``rvt2``, ``c2f_ram``, ``c_ram``, ``gpa_rvt2``, ``gpa_c2f_ram`` on the
eight Panda tasks.

One command records the demos (``--demos`` per task), pretrains one keyframe grasp detector (for
the ``gpa_*`` policies), trains the keyframe policies multi-task with one preset, evaluates each
run's last checkpoint (RVT evaluates the final model) on ``--episodes`` per task, measures per
task which stage of each fails on its own training inputs (``evaluation.keyframe_offline``), times
one keyframe prediction of each, and writes
``benchmarks/results/keyframe_compare.json`` and ``keyframe_compare.png`` (success per task with
95% intervals, the training curves, the latency). Everything resumes: recordings and training
runs continue where they stopped, and a finished evaluation is never redone. A policy with no
run under ``--root`` keeps its row of the results file already there (same preset, sizes, demos,
episodes and seeds), so the comparison can be finished policy by policy on machines whose run
folders do not survive; each row says when it was measured.

    python -m benchmarks.keyframe_compare --root RUNS [--demos 20] [--episodes 50]
        [--policies rvt2 c2f_ram ...] [--preset cpu] [--steps N] [--jobs 2] [--stage data|...|table]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import torch

from aloha_gpa.envs import SUITES
from aloha_gpa.evaluation import ordering
from aloha_gpa.evaluation.keyframe.offline import offline_metrics_per_task, training_files
from aloha_gpa.evaluation.keyframe.speed import keyframe_fps_rows
from aloha_gpa.evaluation.results import EVAL_SEED
from aloha_gpa.files import write_json
from aloha_gpa.precision import native_bf16
from aloha_gpa.training.config import preset_keyframe_model
from aloha_gpa.training.loading import load_policy
from benchmarks.common import (
    FP32,
    RESULTS_DIR,
    earlier_results,
    in_parallel,
    machine,
    merge_rows,
    require_trained,
    run_command,
    run_main,
    today,
    trained_step,
)

TASKS = (
    "open_drawer",
    "slide_block_to_color_target",
    "push_buttons",
    "stack_blocks",
    "close_jar",
    "meat_off_grill",
    "turn_tap",
    "insert_onto_square_peg",
)
"""The eight tasks of the committed comparison (``--tasks`` takes any of the suite's)."""
POLICIES = ("rvt2", "c2f_ram", "c_ram", "gpa_rvt2", "gpa_c2f_ram")
STAGES = ("data", "grasp", "train", "eval", "offline", "fps", "table")
PROTOCOL = 2
"""What the policy rows measure, raised whenever the labels, the tasks or the networks change it, so
rows of another protocol are not kept beside new ones. 1: every input paired with every later
keyframe; 2: RVT's next-keyframe chains, the Panda tasks checked against RLBench, GPA's fused
features in the translation heatmap."""
CLAIMS = (("gpa_rvt2", "rvt2"), ("gpa_c2f_ram", "c2f_ram"), ("c2f_ram", "c_ram"))
"""The paper's orderings (first >= second), judged on the pooled held-out episodes of both rows."""


def record(root: Path, tasks: list[str], demos: int, jobs: int) -> None:
    """``aloha-gpa generate`` per task (resumes a partial folder)."""

    def one(task: str, threads: int) -> None:
        argv = ["generate", "--task", task, "--episodes", str(demos), "--out", str(root / "data" / task)]
        run_command([*argv, "--fast-render"], threads, root / "logs" / f"generate_{task}.log")

    in_parallel(one, tasks, jobs)


def detector_folder(root: Path) -> Path:
    return root / "grasp"


def pretrain(root: Path, args: argparse.Namespace) -> None:
    """The keyframe grasp detector of the gpa_* policies (skipped when it exists)."""
    if not any(policy.startswith("gpa_") for policy in args.policies):
        return
    out = detector_folder(root)
    if (out / "model.safetensors").is_file():
        return
    argv = ["pretrain-grasp", "--data", str(root / "data"), "--tasks", *args.tasks, "--preset", args.preset]
    threads = max(1, (os.cpu_count() or 1) // args.jobs)  # --jobs: how many runs share the machine
    run_command([*argv, "--out", str(out), *FP32], threads, root / "logs" / "pretrain_grasp.log")


def train(root: Path, args: argparse.Namespace) -> None:
    """Train (or resume) every policy multi-task, side by side."""

    def one(policy: str, threads: int) -> None:
        run, log = root / "runs" / policy, root / "logs" / f"train_{policy}.log"
        steps = ["--steps", str(args.steps)] if args.steps else []
        if trained_step(run) > 0:
            run_command(["train", "--resume", str(run), *steps], threads, log)
            return
        argv = ["train", "--policy", policy, "--data", str(root / "data"), "--tasks", *args.tasks]
        if policy.startswith("gpa_"):
            argv += ["--grasp-checkpoint", str(detector_folder(root))]
        run_command([*argv, "--preset", args.preset, "--out", str(run), *steps, *FP32], threads, log)

    in_parallel(one, list(args.policies), args.jobs)


def evaluation_folder(root: Path, policy: str, episodes: int) -> Path:
    return root / "evals" / f"{policy}_last_{episodes}ep"


def evaluate(root: Path, args: argparse.Namespace) -> None:
    """Evaluate every run's last checkpoint (skipped when its eval_info.json exists)."""

    def one(policy: str, threads: int) -> None:
        out = evaluation_folder(root, policy, args.episodes)
        if (out / "eval_info.json").is_file():
            return
        require_trained(root / "runs" / policy)
        checkpoint = root / "runs" / policy / "checkpoints" / "last"
        argv = ["eval", "--checkpoint", str(checkpoint), "--tasks", *args.tasks]
        argv += ["--episodes", str(args.episodes), "--seed", str(EVAL_SEED), "--out", str(out)]
        run_command(argv, threads, root / "logs" / f"eval_{policy}.log")

    in_parallel(one, list(args.policies), args.jobs)


def offline_file(root: Path, policy: str) -> Path:
    return root / "offline" / f"{policy}.json"


def offline(root: Path, args: argparse.Namespace) -> None:
    """Per task, each run's per-stage errors on its training inputs (skipped when measured)."""
    torch.set_num_threads(os.cpu_count() or 1)
    for policy in args.policies:
        out = offline_file(root, policy)
        if out.is_file():
            continue
        run = root / "runs" / policy
        require_trained(run)
        model, _ = load_policy(run / "checkpoints" / "last")
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json(out, offline_metrics_per_task(model, training_files(run)))


def read_curve(run: Path) -> dict[str, list]:
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line]
    train = [(r["step"], r["loss"]) for r in records if "loss" in r]
    val = [(r["step"], r["val_loss"]) for r in records if "val_loss" in r]
    # time_s counts from each (re)start of the run, so a resumed run has several segments: the
    # wall time spent is the sum of each segment's last value (steps redone after a kill included).
    seconds = [r["time_s"] for r in records if "time_s" in r]
    ends = [
        t
        for t, following in zip(seconds, [*seconds[1:], None], strict=True)
        if following is None or following < t
    ]
    return {"train": train, "val": val, "seconds": sum(ends) if ends else None}


def table(root: Path, args: argparse.Namespace, latency: list[dict]) -> dict[str, Any]:
    """Per policy: the per-task rates and their mean, the curve, the step time, the latency.

    A policy without a run under ``root`` keeps its row from the results file already there when
    that file measured the same experiment (protocol, preset, sizes, demos, episodes, seeds); so
    does the detector's validation when ``root`` has none. The latency rows time the networks,
    not a training: ``root``'s rows replace the earlier file's of the same policy, preset and
    precision, and the others are kept, whatever the file's experiment.
    """
    identity = {
        "protocol": PROTOCOL,
        "preset": args.preset,
        "sizes": preset_keyframe_model(args.preset),
        "demos_per_task": args.demos,
        "episodes_per_task": args.episodes,
        "first_seed": EVAL_SEED,
    }
    path = args.results / "keyframe_compare.json"
    earlier = earlier_results(path, identity) or {}
    kept = earlier.get("policies", {})
    rows = {}
    for policy in POLICIES:
        run = root / "runs" / policy
        if policy in args.policies and (run / "config.json").is_file():
            rows[policy] = policy_row(root, run, policy, args.episodes)
        elif policy in kept:  # rows from before rows were stamped: the earlier table's machine
            rows[policy] = {"machine": earlier.get("machine"), **kept[policy]}
    return {
        "machine": machine(),
        **identity,
        "policies": rows,
        "orderings": orderings(rows),
        "detector": _detector_validation(root) or earlier.get("detector"),
        "latency": merge_rows(
            (earlier_results(path, {}) or {}).get("latency", []), latency, key=_latency_key
        ),
    }


def orderings(rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Each of ``CLAIMS`` whose two rows are evaluated: their pooled rates, the difference's 95%
    interval and whether it supports the claim, contradicts it or cannot separate the two."""
    pooled = {
        policy: (row["evaluation"]["pooled"]["successes"], row["evaluation"]["pooled"]["episodes"])
        for policy, row in rows.items()
        if row.get("evaluation")
    }
    return [ordering(f"{a} >= {b}", pooled[a], pooled[b]) for a, b in CLAIMS if a in pooled and b in pooled]


def _latency_key(row: dict[str, Any]) -> tuple:
    return row.get("policy"), row.get("preset"), row.get("precision")


def policy_row(root: Path, run: Path, policy: str, episodes: int) -> dict[str, Any]:
    """One policy's row from its run folder and (when finished) its evaluation."""
    config = json.loads((run / "config.json").read_text())["train"]
    curve = read_curve(run)
    steps = trained_step(run)
    info = evaluation_folder(root, policy, episodes) / "eval_info.json"
    stages = offline_file(root, policy)
    return {
        "steps": steps,
        "batch_size": config["batch_size"],
        "seconds_per_step": curve["seconds"] / steps if curve["seconds"] and steps else None,
        "curve": curve,
        "evaluation": json.loads(info.read_text())["summary"] if info.is_file() else None,
        "offline": json.loads(stages.read_text()) if stages.is_file() else None,
        "bf16": config["bf16"],
        "measured": today(),
        "machine": machine(),
    }


def _detector_validation(root: Path) -> dict[str, Any] | None:
    meta = detector_folder(root) / "config.json"
    return json.loads(meta.read_text())["validation"] if meta.is_file() else None


def print_table(payload: dict[str, Any]) -> None:
    policies = [p for p, row in payload["policies"].items() if row["evaluation"]]
    if not policies:
        print("no evaluation yet")
        return
    print(f"{'task':<30}" + "".join(f"{p:>26}" for p in policies))
    for task in payload["policies"][policies[0]]["evaluation"]["tasks"]:
        cells = []
        for policy in policies:
            rate = payload["policies"][policy]["evaluation"]["tasks"][task]
            low, high = rate["ci95"]
            cells.append(
                f"{rate['successes']:>3}/{rate['episodes']} {rate['rate']:4.0%} [{low:3.0%}-{high:3.0%}]"
            )
        print(f"{task:<30}" + "".join(f"{cell:>26}" for cell in cells))
    means = [f"{payload['policies'][p]['evaluation']['average_rate']:.1%}" for p in policies]
    print(f"{'average (mean of tasks)':<30}" + "".join(f"{m:>26}" for m in means))
    for claim in payload.get("orderings", []):
        low, high = claim["ci95"]
        print(f"{claim['claim']}: {claim['difference']:+.1%} [{low:+.1%} to {high:+.1%}], {claim['verdict']}")
    diagnosed = [p for p in policies if payload["policies"][p].get("offline")]
    if diagnosed:
        print("\non the training inputs: pipeline within 1 cm / coarse point in reach / rotation")
        for task in payload["policies"][diagnosed[0]]["offline"]:
            cells = [_stages_cell(payload["policies"][p]["offline"][task]) for p in diagnosed]
            print(f"{task:<30}" + "".join(f"{cell:>26}" for cell in cells))


def _stages_cell(metrics: dict[str, Any]) -> str:
    """One task's offline metric as ``pipeline / reach / rotation`` (module docstring)."""
    names = ("pipeline_within_1cm", "coarse_in_zoom_reach", "rotation_within_1_bin")
    return " / ".join(f"{metrics[name]:.0%}" for name in names)


def plot(payload: dict[str, Any], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, (rates, curves) = plt.subplots(1, 2, figsize=(13, 4.5))
    evaluated = {p: row for p, row in payload["policies"].items() if row["evaluation"]}
    width = 0.8 / max(1, len(evaluated))
    for index, (policy, row) in enumerate(evaluated.items()):
        tasks = list(row["evaluation"]["tasks"])
        values = [row["evaluation"]["tasks"][t] for t in tasks]
        x = [i + index * width for i in range(len(tasks))]
        heights = [v["rate"] for v in values]
        errors = [[v["rate"] - v["ci95"][0] for v in values], [v["ci95"][1] - v["rate"] for v in values]]
        rates.bar(x, heights, width, yerr=errors, capsize=2, label=policy)
        rates.set_xticks(
            [i + width * (len(evaluated) - 1) / 2 for i in range(len(tasks))],
            tasks,
            rotation=35,
            ha="right",
            fontsize=8,
        )
    rates.set(ylabel="success (95% Wilson)", ylim=(0, 1), title="success per task")
    rates.legend()
    for index, (policy, row) in enumerate(payload["policies"].items()):
        if row["curve"]["train"]:
            curves.plot(*zip(*row["curve"]["train"], strict=True), color=f"C{index}", label=f"{policy} train")
        if row["curve"]["val"]:
            curves.plot(
                *zip(*row["curve"]["val"], strict=True), "o--", color=f"C{index}", label=f"{policy} val"
            )
    curves.set(
        xlabel="step",
        ylabel="loss (sum of the CE terms)",
        title="training",
    )
    curves.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", type=Path, required=True, help="folder for data, runs and evaluations")
    parser.add_argument(
        "--tasks",
        nargs="+",
        default=list(TASKS),
        choices=SUITES["panda"].tasks,
        help="Panda tasks (default: the eight of the table)",
    )
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--demos", type=int, default=20, help="demos per task (default: 20)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes per task (default: 50)")
    parser.add_argument("--preset", default="cpu", help="training preset (default: cpu)")
    parser.add_argument("--steps", type=int, help="training steps (default: the preset's)")
    parser.add_argument("--jobs", type=int, default=2, help="runs side by side (default: 2)")
    parser.add_argument("--iterations", type=int, default=10, help="timed predictions per latency row")
    parser.add_argument("--stage", choices=STAGES, help="run only this stage (default: all, in order)")
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, help="where keyframe_compare.* go")
    args = parser.parse_args(argv)
    root = args.root
    stages = STAGES if args.stage is None else (args.stage,)
    if "data" in stages:
        record(root, args.tasks, args.demos, args.jobs)
    if "grasp" in stages:
        pretrain(root, args)
    if "train" in stages:
        train(root, args)
    if "eval" in stages:
        evaluate(root, args)
    if "offline" in stages:
        offline(root, args)
    latency_file = root / "latency.json"
    if "fps" in stages:
        precisions = ("fp32", "bf16") if native_bf16() else ("fp32",)  # emulated bf16: hours
        rows = keyframe_fps_rows(
            list(args.policies), presets=("cpu", "paper"), precisions=precisions, iterations=args.iterations
        )
        measured = {"machine": machine(), "measured": today()}
        latency_file.write_text(json.dumps([{**row, **measured} for row in rows], indent=2))
    payload = {}
    if "table" in stages:
        latency = json.loads(latency_file.read_text()) if latency_file.is_file() else []
        payload = table(root, args, latency)
        args.results.mkdir(parents=True, exist_ok=True)
        write_json(args.results / "keyframe_compare.json", payload)
        plot(payload, args.results / "keyframe_compare.png")
        print_table(payload)
    return payload


if __name__ == "__main__":
    run_main(main)
