"""The paper's ALOHA table, measured: act, ram, gpa_act, gpa_ram per task, rate and seed.

One command records the demos each cell needs (50 per task and rate), pretrains one grasp
detector per task, rate and image size, trains every run, evaluates each run's ``best`` (lowest
validation loss) and ``last`` checkpoint with the action queue and, where the plan says so, with
ACT's temporal ensembling, evaluates learning-curve checkpoints, and writes
``benchmarks/results/aloha_table.json`` (``rows`` and ``learning_curves``) and ``aloha_table.png``.
Everything resumes: recordings and training runs continue where they stopped, and a finished
evaluation (one JSON file per checkpoint, inference mode and episode count) is never redone.
The results file is the table's memory across machines: its rows that the runs under ``--root``
cannot rebuild are kept (same plan and seeds), so the matrix can be finished cell by cell in
sessions whose run folders do not survive; each row says when it was measured.

    python -m benchmarks.aloha_table --root RUNS --next      # the next missing cell, start to end
    python -m benchmarks.aloha_table --root RUNS [--plan paper|smoke] [--tasks ...] [--rates ...]
        [--policies ...] [--seeds ...] [--preset paper] [--jobs 2] [--stage data|...|table]

``--plan paper`` is the matrix of the paper's table in the order its cells are worth running (see
``paper_plan``); the filters restrict it. ``--next`` runs only the first selected cell not yet
finished and rewrites the results file after each of its evaluations, so each row can be
committed the moment it exists. ``--jobs N`` trains / evaluates N cells side by side, each with
``cores // N`` torch threads.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from aloha_gpa.evaluation import ordering, wilson_interval
from aloha_gpa.evaluation.results import EVAL_SEED
from aloha_gpa.files import write_json
from aloha_gpa.training.config import preset_training
from benchmarks.common import (
    FP32,
    RESULTS_DIR,
    StageError,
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

BUDGETS = {"short": {"steps": 7500, "lr": 2e-4}}
"""Named training budgets of the table: the preset's model and schedule with these steps and this
learning rate (network and trunk). ``short``: half the ``cpu`` preset's 15k steps at twice its
learning rate, so that one cell (training and its evaluations) ends within ~150 minutes on two
cores (``gpa_ram``: 0.75 s a step on the AVX2 EPYC, ``benchmarks/aloha_step.py``). Every cell's
detector and run train in fp32 (``common.FP32``)."""
CLAIMS = (("gpa_ram", "act"), ("gpa_ram", "ram"), ("ram", "act"))
"""The paper's orderings (first > second), judged per setting on the final stage's successes."""
STRIDE = 32
"""The ResNet trunk's stride: an HxW image gives (H/32)(W/32) tokens per camera."""


@dataclass(frozen=True)
class Cell:
    """One training run and how it is evaluated.

    Attributes:
        task, control_hz, policy, seed: what is trained (``seed``: the training seed).
        preset: the training preset (``aloha-gpa train --preset``).
        budget: a name of :data:`BUDGETS` (its steps and learning rate), or ``None``: the preset's.
        image_size: the policy's input size (and the size its demos are recorded at); ``None``:
            the preset's.
        steps: training steps, overriding the budget's (probes only).
        inference: evaluation modes, ``queue`` and/or ``ensemble`` (ACT's m = 0.01, on the
            ``last`` checkpoint only).
        curve_steps: checkpoints (``step_N``) evaluated for the learning curves.
    """

    task: str
    control_hz: int
    policy: str
    seed: int = 0
    preset: str = "cpu"
    budget: str | None = None
    image_size: tuple[int, int] | None = None
    steps: int | None = None
    inference: tuple[str, ...] = ("queue",)
    curve_steps: tuple[int, ...] = ()

    @property
    def name(self) -> str:
        size = "" if self.image_size is None else f"_{self.image_size[0]}x{self.image_size[1]}"
        budget = f"_{self.budget}" if self.budget else ""
        return f"{self.policy}_{self.preset}{budget}_seed{self.seed}{size}"

    @property
    def data_name(self) -> str:
        return f"{self.task}_{self.control_hz}hz"


@dataclass(frozen=True)
class Plan:
    """A set of cells and how their data is recorded and their evaluations sized."""

    name: str
    cells: tuple[Cell, ...]
    demos: int = 50
    record_size: tuple[int, int] | None = None
    eval_episodes: int = 100
    curve_episodes: int = 50
    ensemble: float = 0.01
    ensemble_episodes: int = 50
    eval_envs: int = 1
    extra_train_flags: tuple[str, ...] = field(default=())


def paper_plan() -> Plan:
    """The paper's table in the order its cells are worth running (``--next`` takes the first
    missing one): insertion 50 Hz ``act`` and ``gpa_ram``; insertion 100 Hz, transfer cube 100 Hz
    and 50 Hz, the same pair; insertion 50 Hz ``ram`` and ``gpa_act``; insertion 50 Hz training
    seeds 1 and 2 of the pair; 100 Hz ``ram`` and ``gpa_act`` on both tasks (the paper's 100 Hz
    ablation rows); transfer cube 50 Hz ``ram`` and ``gpa_act``; the insertion pair at 240x320
    (80 tokens per camera) last. Every cell trains with the ``short`` budget and evaluates its
    ``step_2500`` and ``step_5000`` checkpoints (a third and two thirds of it) for the learning
    curves. ACT's temporal ensembling (a policy query every step: ~28 s an insertion episode
    against ~1 s with the queue) does not fit beside them: it has cells of its own, the insertion
    50 Hz pair again (the same seeded run, retrained where its folder is gone) on
    ``ensemble_episodes``, before the 240x320 pair."""
    pair, ablation = ("act", "gpa_ram"), ("ram", "gpa_act")
    order = [
        *(("insertion", 50, p, 0) for p in pair),
        *(("insertion", 100, p, 0) for p in pair),
        *(("transfer_cube", 100, p, 0) for p in pair),
        *(("transfer_cube", 50, p, 0) for p in pair),
        *(("insertion", 50, p, 0) for p in ablation),
        *(("insertion", 50, p, seed) for seed in (1, 2) for p in pair),
        *((task, 100, p, 0) for task in ("insertion", "transfer_cube") for p in ablation),
        *(("transfer_cube", 50, p, 0) for p in ablation),
    ]

    def cell(task: str, hz: int, policy: str, seed: int, size: tuple[int, int] | None = None) -> Cell:
        return Cell(task, hz, policy, seed, budget="short", image_size=size, curve_steps=(2500, 5000))

    cells = [cell(*entry) for entry in order]
    cells += [Cell("insertion", 50, p, 0, budget="short", inference=("ensemble",)) for p in pair]
    cells += [cell("insertion", 50, policy, 0, (240, 320)) for policy in pair]
    return Plan("paper", tuple(cells))


def smoke_plan() -> Plan:
    """Two tiny policies on two tiny demos, two evaluation episodes: the command's plumbing."""
    cells = tuple(
        Cell(
            "transfer_cube",
            50,
            policy,
            preset="smoke",
            steps=20,
            inference=("queue", "ensemble"),
            curve_steps=(10,),
        )
        for policy in ("act", "gpa_ram")
    )
    return Plan(
        "smoke", cells, demos=2, record_size=(60, 80), eval_episodes=2, curve_episodes=2, ensemble_episodes=2
    )


PLANS = {"paper": paper_plan, "smoke": smoke_plan}


class Layout:
    """Where every artefact of a plan lives under ``root``."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def data(self, cell: Cell, record_size: tuple[int, int]) -> Path:
        return self.root / "data" / f"{cell.data_name}_{record_size[0]}x{record_size[1]}"

    def grasp(self, cell: Cell, image_size: tuple[int, int]) -> Path:
        return self.root / "grasp" / f"{cell.data_name}_{image_size[0]}x{image_size[1]}"

    def run(self, cell: Cell) -> Path:
        return self.root / "runs" / cell.data_name / cell.name

    def evaluation(self, cell: Cell, checkpoint: str, inference: str, episodes: int) -> Path:
        return (
            self.root / "evals" / cell.data_name / cell.name / f"{checkpoint}_{inference}_{episodes}ep.json"
        )


def budget_steps(cell: Cell) -> int:
    """The cell's training steps: its own, else its budget's, else the preset's."""
    budget = BUDGETS[cell.budget] if cell.budget else {}
    return cell.steps or budget.get("steps") or int(preset_training(cell.preset)["steps"])


def budget_lr(cell: Cell) -> float:
    """The cell's learning rate (network and trunk): its budget's, else the preset's."""
    return BUDGETS[cell.budget]["lr"] if cell.budget else float(preset_training(cell.preset)["lr"])


def input_size(cell: Cell) -> tuple[int, int]:
    """The policy's input size (the preset's unless the cell says otherwise)."""
    return cell.image_size or tuple(preset_training(cell.preset)["input_size"])


def record_size(plan: Plan, cell: Cell) -> tuple[int, int]:
    """The size ``cell``'s demos are recorded at: the plan's, else the policy's input size (so
    that evaluation renders what training fed)."""
    return plan.record_size or input_size(cell)


def data(plan: Plan, layout: Layout, cell: Cell) -> Path:
    """The folder of ``cell``'s demos."""
    return layout.data(cell, record_size(plan, cell))


def record(plan: Plan, layout: Layout, cells: list[Cell], threads: int) -> None:
    """50 scripted demos per task, rate and size (fast rendering), resumably."""
    folders = {data(plan, layout, c): c for c in cells}
    for folder, cell in sorted(folders.items()):
        data_name = folder.name
        height, width = record_size(plan, cell)
        size = f"{height}x{width}"
        argv = [
            "generate",
            "--task",
            cell.task,
            "--hz",
            str(cell.control_hz),
            "--episodes",
            str(plan.demos),
            "--image-size",
            size,
            "--fast-render",
            "--workers",
            str(max(1, threads)),
            "--out",
            str(folder),
        ]
        if (folder / "manifest.json").is_file() and len(list(folder.glob("episode_*.hdf5"))) >= plan.demos:
            continue
        print(f"recording {data_name} ({plan.demos} demos at {size})", flush=True)
        run_command(argv, 1, layout.root / "logs" / f"generate_{data_name}.log")


def pretrain(plan: Plan, layout: Layout, cells: list[Cell], threads: int) -> None:
    """One grasp detector per task, rate and input size, for the gpa_* cells."""
    done = set()
    for cell in cells:
        size = input_size(cell)
        folder = layout.grasp(cell, size)
        if not cell.policy.startswith("gpa_") or folder in done:
            continue
        done.add(folder)
        if (folder / "model.safetensors").is_file():
            continue
        print(f"pretraining the grasp detector {folder.name}", flush=True)
        argv = [
            "pretrain-grasp",
            "--data",
            str(data(plan, layout, cell)),
            "--preset",
            cell.preset,
            "--input-size",
            f"{size[0]}x{size[1]}",
            "--out",
            str(folder),
            *FP32,
        ]
        run_command(argv, threads, layout.root / "logs" / f"grasp_{folder.name}.log")


def train_cell(plan: Plan, layout: Layout, cell: Cell, threads: int) -> None:
    """Train (or resume, or skip) one cell's run."""
    run, steps = layout.run(cell), budget_steps(cell)
    log = layout.root / "logs" / f"train_{cell.data_name}_{cell.name}.log"
    if trained_step(run) >= steps:
        return
    if trained_step(run) > 0:
        print(f"resuming {cell.data_name}/{cell.name} at step {trained_step(run)} of {steps}", flush=True)
        run_command(["train", "--resume", str(run), "--steps", str(steps)], threads, log)
        require_trained(run, steps)
        return
    size = input_size(cell)
    argv = [
        "train",
        "--policy",
        cell.policy,
        "--data",
        str(data(plan, layout, cell)),
        "--preset",
        cell.preset,
        "--steps",
        str(steps),
        "--seed",
        str(cell.seed),
        "--input-size",
        f"{size[0]}x{size[1]}",
        "--out",
        str(run),
        *FP32,
        *plan.extra_train_flags,
    ]
    if cell.budget:
        argv += ["--lr", str(budget_lr(cell)), "--lr-backbone", str(budget_lr(cell))]
    if cell.policy.startswith("gpa_"):
        argv += ["--grasp-checkpoint", str(layout.grasp(cell, size))]
    print(f"training {cell.data_name}/{cell.name} ({steps} steps, {threads} threads)", flush=True)
    run_command(argv, threads, log)
    require_trained(run, steps)


@dataclass(frozen=True)
class EvalJob:
    """One evaluation: a checkpoint of a cell, an inference mode, an episode count."""

    cell: Cell
    checkpoint: str
    inference: str
    episodes: int


def eval_jobs(plan: Plan, cells: list[Cell]) -> list[EvalJob]:
    """Per cell: ``last`` in each inference mode (ensembling, a policy query every step, on fewer
    episodes); with the queue, ``best`` and the curve checkpoints."""
    jobs = []
    for cell in cells:
        for mode in cell.inference:
            episodes = plan.ensemble_episodes if mode == "ensemble" else plan.eval_episodes
            jobs.append(EvalJob(cell, "last", mode, episodes))
        if "queue" in cell.inference:
            jobs.append(EvalJob(cell, "best", "queue", plan.eval_episodes))
            jobs += [EvalJob(cell, f"step_{s:07d}", "queue", plan.curve_episodes) for s in cell.curve_steps]
    return jobs


def checkpoint_step(checkpoint: Path) -> int:
    """The training step a checkpoint folder holds."""
    return json.loads((checkpoint / "config.json").read_text())["step"]


def evaluate_job(plan: Plan, layout: Layout, job: EvalJob, threads: int) -> None:
    """Evaluate one checkpoint (skipped when its JSON exists) in a subprocess with ``threads``."""
    out = layout.evaluation(job.cell, job.checkpoint, job.inference, job.episodes)
    if out.is_file():
        return
    checkpoints = layout.run(job.cell) / "checkpoints"
    checkpoint = checkpoints / job.checkpoint
    if not checkpoint.is_dir():
        raise StageError(f"{checkpoint}: missing; train the cell first")
    last = layout.evaluation(job.cell, "last", job.inference, job.episodes)
    same_weights = job.checkpoint == "best" and (
        checkpoint_step(checkpoint) == checkpoint_step(checkpoints / "last")
    )
    if same_weights and last.is_file():  # best is last: its evaluation, not run twice
        write_json(out, {**json.loads(last.read_text()), "same_as": "last", "minutes": 0.0})
        print(f"{job.cell.data_name}/{job.cell.name}: best is last, its evaluation reused", flush=True)
        return
    argv = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--episodes",
        str(job.episodes),
        "--seed",
        str(EVAL_SEED),
        "--envs",
        str(plan.eval_envs),
        "--out",
        str(out.with_suffix("")),
    ]
    if job.inference == "ensemble":
        argv += ["--temporal-ensemble", str(plan.ensemble)]
    print(f"evaluating {job.cell.data_name}/{job.cell.name} {job.checkpoint} {job.inference}", flush=True)
    started = time.perf_counter()
    run_command(argv, threads, layout.root / "logs" / f"eval_{job.cell.data_name}_{job.cell.name}.log")
    info = json.loads((out.with_suffix("") / "eval_info.json").read_text())
    info["minutes"] = (time.perf_counter() - started) / 60
    write_json(out, info)


def paper_fps() -> dict[str, float]:
    """Paper-size bf16 FPS per policy (1 camera, Mamba-1 RAM) from ``policy_fps.json``."""
    path = RESULTS_DIR / "policy_fps.json"
    if not path.is_file():
        return {}
    rows = json.loads(path.read_text())["policies"]
    return {
        r["policy"]: r["fps"]
        for r in rows
        if r["cameras"] == 1 and r["precision"] == "bf16" and r.get("ram_mixer", "mamba") == "mamba"
    }


def rates(summary: dict[str, Any]) -> dict[str, Any]:
    """Stage counts, rates and 95% Wilson intervals of an ``eval_info.json`` summary."""
    n = summary["episodes"]
    stages = {name: s["successes"] for name, s in summary["stages"].items()}
    intervals = {name: list(wilson_interval(count, n)) for name, count in stages.items()}
    strict = summary["strict_success"]["successes"]
    return {
        "episodes": n,
        "stages": stages,
        "rates": {name: count / n for name, count in stages.items()},
        "ci95": intervals,
        "success": summary["success"]["successes"],
        "strict_success": strict,
        "strict_ci95": list(wilson_interval(strict, n)),
    }


def row(layout: Layout, job: EvalJob, fps: dict[str, float]) -> dict[str, Any]:
    """One table row: what was trained, how it was evaluated, what it reached."""
    cell, run = job.cell, layout.run(job.cell)
    info = json.loads(layout.evaluation(cell, job.checkpoint, job.inference, job.episodes).read_text())
    checkpoint = json.loads((run / "checkpoints" / job.checkpoint / "config.json").read_text())
    size = input_size(cell)
    metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line]
    return {
        "policy": cell.policy,
        "task": cell.task,
        "control_hz": cell.control_hz,
        "train_seed": cell.seed,
        "preset": cell.preset,
        "budget": cell.budget,
        "lr": budget_lr(cell),
        "inference": job.inference,
        "checkpoint": job.checkpoint,
        "steps": checkpoint["step"],
        "budget_steps": budget_steps(cell),
        "image_size": list(size),
        "tokens_per_camera": (size[0] // STRIDE) * (size[1] // STRIDE),
        "train_minutes": max(r.get("time_s", 0.0) for r in metrics) / 60,
        "eval_minutes": info.get("minutes"),
        "paper_size_bf16_fps": fps.get(cell.policy),
        "bf16": checkpoint["train"]["bf16"],
        "measured": today(),
        "machine": machine(),
        **rates(info["summary"]),
    }


def row_key(row: dict[str, Any]) -> tuple:
    """What a row measured: the cell, the checkpoint, the inference mode, the episode count."""
    fields = ("policy", "task", "control_hz", "train_seed", "preset", "checkpoint", "inference", "episodes")
    return (*(row[name] for name in fields), tuple(row["image_size"]), row.get("budget"))


def table(plan: Plan, layout: Layout, cells: list[Cell], results: Path) -> dict[str, Any]:
    """Every finished evaluation as rows (best / last checkpoints) and learning curves.

    Rows in the results file already at ``results`` (same plan and evaluation seeds) that the runs
    under ``layout`` cannot rebuild are kept, so cells finished on another machine or in a lost
    run folder stay in the table; a cell evaluated here replaces its earlier row.
    """
    fps = paper_fps()
    rows, curves = [], []
    for job in eval_jobs(plan, cells):
        if not layout.evaluation(job.cell, job.checkpoint, job.inference, job.episodes).is_file():
            continue
        (curves if job.checkpoint.startswith("step_") else rows).append(row(layout, job, fps))
    identity = {"plan": plan.name, "eval_seed": EVAL_SEED}
    earlier = earlier_results(results, identity) or {}
    order = {job_key(job): i for i, job in enumerate(eval_jobs(plan, list(plan.cells)))}

    def in_plan_order(merged: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return sorted(merged, key=lambda r: order.get(row_key(r), len(order)))

    merged = in_plan_order(merge_rows(earlier.get("rows", []), rows, row_key))
    return {
        "machine": machine(),
        **identity,
        "rows": merged,
        "learning_curves": in_plan_order(merge_rows(earlier.get("learning_curves", []), curves, row_key)),
        "orderings": orderings(merged),
    }


def orderings(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each of ``CLAIMS`` in every setting (everything of :func:`row_key` but the policy) where
    both policies have a row: their success, the difference's 95% interval, and whether it
    supports the claim, contradicts it or cannot separate the two."""
    settings: dict[tuple, dict[str, dict[str, Any]]] = {}
    for r in rows:
        settings.setdefault(row_key(r)[1:], {})[r["policy"]] = r
    judged = []
    for by_policy in settings.values():
        for a, b in CLAIMS:
            if a in by_policy and b in by_policy:
                first, second = by_policy[a], by_policy[b]
                claim = ordering(
                    f"{a} > {b}",
                    (first["success"], first["episodes"]),
                    (second["success"], second["episodes"]),
                )
                setting = {name: first[name] for name in ("task", "control_hz", "train_seed", "checkpoint")}
                judged.append({**setting, "inference": first["inference"], **claim})
    return judged


def job_key(job: EvalJob) -> tuple:
    """The :func:`row_key` of the row ``job``'s evaluation gives."""
    cell = job.cell
    fields = (cell.policy, cell.task, cell.control_hz, cell.seed, cell.preset, job.checkpoint)
    return (*fields, job.inference, job.episodes, tuple(input_size(cell)), cell.budget)


def progress(plan: Plan, layout: Layout, cells: list[Cell], results: Path) -> list[dict[str, Any]]:
    """Where each cell stands: demos recorded, steps trained, evaluations finished (here or as a
    row of the committed results file), so a matrix spread over sessions shows what is left."""
    earlier = earlier_results(results, {"plan": plan.name, "eval_seed": EVAL_SEED}) or {}
    committed = {row_key(r) for r in earlier.get("rows", []) + earlier.get("learning_curves", [])}
    states = []
    for cell in cells:
        jobs = eval_jobs(plan, [cell])
        evaluated = [
            layout.evaluation(j.cell, j.checkpoint, j.inference, j.episodes).is_file()
            or job_key(j) in committed
            for j in jobs
        ]
        states.append(
            {
                "cell": f"{cell.data_name}/{cell.name}",
                "demos": len(list(data(plan, layout, cell).glob("episode_*.hdf5"))),
                "trained_step": trained_step(layout.run(cell)),
                "budget_steps": budget_steps(cell),
                "evaluations": sum(evaluated),
                "evaluations_planned": len(jobs),
            }
        )
    return states


def print_progress(states: list[dict[str, Any]]) -> None:
    """One line per cell of :func:`progress`, then the steps and evaluations left in all."""
    print(f"{'cell':<44} {'demos':>5} {'trained':>13} {'evaluations':>11}")
    for s in states:
        trained = f"{s['trained_step']}/{s['budget_steps']}"
        evaluations = f"{s['evaluations']}/{s['evaluations_planned']}"
        print(f"{s['cell']:<44} {s['demos']:>5} {trained:>13} {evaluations:>11}")
    left = sum(max(0, s["budget_steps"] - s["trained_step"]) for s in states)
    print(
        f"{left} training steps and {sum(s['evaluations_planned'] - s['evaluations'] for s in states)}"
        " evaluations left"
    )


def print_table(payload: dict[str, Any], checkpoint: str = "best") -> None:
    """The paper's layout: per policy and setting, the subtask rates, strict success, FPS."""
    print(
        f"\n{'task':<14} {'Hz':>3} {'policy':<8} {'seed':>4} {'tok':>4} {'mode':<8} stages (rate [95% CI])"
        f"{'':>30} strict   FPS  steps train-min"
    )
    for r in payload["rows"]:
        if r["checkpoint"] != checkpoint:
            continue
        cells = "  ".join(
            f"{name} {r['rates'][name]:.0%} [{lo:.0%},{hi:.0%}]" for name, (lo, hi) in r["ci95"].items()
        )
        fps = f"{r['paper_size_bf16_fps']:.1f}" if r["paper_size_bf16_fps"] else "-"
        setting = f"{r['task']:<14} {r['control_hz']:>3} {r['policy']:<8} {r['train_seed']:>4}"
        strict = r["strict_success"] / r["episodes"]
        print(
            f"{setting} {r['tokens_per_camera']:>4} {r['inference']:<8} {cells}  {strict:.0%} {fps:>5} "
            f"{r['steps']:>6} {r['train_minutes']:>6.1f}"
        )

    for claim in payload.get("orderings", []):
        if claim["checkpoint"] == checkpoint:
            low, high = claim["ci95"]
            setting = (
                f"{claim['task']} {claim['control_hz']} Hz seed {claim['train_seed']} {claim['inference']}"
            )
            print(
                f"{setting}: {claim['claim']} {claim['difference']:+.0%} [{low:+.0%} to {high:+.0%}], "
                f"{claim['verdict']}"
            )


def plot(payload: dict[str, Any], out: Path, checkpoint: str = "best") -> Path:
    """Last-stage success per row with its Wilson interval, grouped by task and rate."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    rows = [r for r in payload["rows"] if r["checkpoint"] == checkpoint]
    figure, axis = plt.subplots(figsize=(max(6, 0.5 * len(rows) + 2), 4))
    for index, r in enumerate(rows):
        last = list(r["rates"])[-1]
        rate, (low, high) = r["rates"][last], r["ci95"][last]
        colour = {"act": "C0", "ram": "C1", "gpa_act": "C2", "gpa_ram": "C3"}[r["policy"]]
        axis.errorbar(index, rate, yerr=[[rate - low], [high - rate]], fmt="o", color=colour, capsize=3)
    labels = [
        f"{r['task'][:6]} {r['control_hz']}Hz\n{r['policy']} s{r['train_seed']} {r['inference'][:3]}"
        f" {r['tokens_per_camera']}t"
        for r in rows
    ]
    axis.set_xticks(range(len(rows)), labels, rotation=90, fontsize=6)
    axis.set(
        ylabel="last-stage success (95% Wilson)",
        ylim=(-0.02, 1.02),
        title=f"ALOHA table ({checkpoint} checkpoints)",
    )
    axis.grid(alpha=0.3)
    figure.tight_layout()
    temporary = out.with_name(f".{out.stem}.tmp{out.suffix}")
    figure.savefig(temporary, dpi=120)
    plt.close(figure)
    os.replace(temporary, out)
    return out


def parse_size(text: str) -> tuple[int, int]:
    """``HxW`` -> (H, W)."""
    height, width = (int(v) for v in text.lower().split("x"))
    return height, width


def select(plan: Plan, args: argparse.Namespace) -> list[Cell]:
    cells = [
        c
        for c in plan.cells
        if (not args.tasks or c.task in args.tasks)
        and (not args.rates or c.control_hz in args.rates)
        and (not args.policies or c.policy in args.policies)
        and (args.seeds is None or c.seed in args.seeds)
        and (args.image_size is None or input_size(c) == args.image_size)
    ]
    if args.preset:  # the budgets and their curve checkpoints are the cpu preset's
        cells = [replace(c, preset=args.preset, budget=None, curve_steps=()) for c in cells]
    return [replace(c, steps=args.steps) if args.steps else c for c in cells]


def main(argv: list[str] | None = None, plan: Plan | None = None) -> dict[str, Any]:
    """Run the command; ``plan`` replaces ``--plan`` (tests)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="folder for data, runs and evaluations")
    parser.add_argument("--plan", choices=PLANS, default="paper", help="the matrix (default: paper)")
    parser.add_argument("--tasks", nargs="+", help="only these tasks (default: the plan's)")
    parser.add_argument("--rates", nargs="+", type=int, help="only these rates (default: the plan's)")
    parser.add_argument("--policies", nargs="+", help="only these policies (default: the plan's)")
    parser.add_argument(
        "--seeds", nargs="+", type=int, help="only these training seeds (default: the plan's)"
    )
    parser.add_argument("--image-size", type=parse_size, help="only cells at this HxW")
    parser.add_argument(
        "--steps", type=int, help="override every cell's budget (probes only; default: the preset's)"
    )
    parser.add_argument(
        "--record-size", type=parse_size, help="HxW of the recorded demos (default: the plan's)"
    )
    parser.add_argument(
        "--preset",
        help="every cell's training preset at its full budget, without learning curves, e.g. paper on a "
        "GPU (default: the plan's)",
    )
    parser.add_argument(
        "--jobs", type=int, default=1, help="cells trained / evaluated side by side (default: 1)"
    )
    parser.add_argument(
        "--stage",
        choices=("data", "grasp", "train", "eval", "table"),
        default="table",
        help="stop after this stage (default: table, everything)",
    )
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, help="where aloha_table.{json,png} go")
    parser.add_argument(
        "--status", action="store_true", help="print where each selected cell stands and exit (runs nothing)"
    )
    parser.add_argument(
        "--next",
        action="store_true",
        help="run only the first selected cell that is not finished, start to end, writing the results "
        "file after each of its evaluations",
    )
    parser.add_argument(
        "--eval-envs", type=int, help="environment processes per evaluation (default: the plan's, 1)"
    )
    args = parser.parse_args(argv)
    plan, layout = plan or PLANS[args.plan](), Layout(args.root)
    if args.record_size:
        plan = replace(plan, record_size=args.record_size)
    if args.eval_envs:
        plan = replace(plan, eval_envs=args.eval_envs)
    cells = select(plan, args)
    name = "aloha_table" if plan.name == "paper" else f"aloha_table_{plan.name}"
    results = args.results / f"{name}.json"
    if args.status:
        print_progress(progress(plan, layout, cells, results))
        return {}
    if args.next:
        cells = next_cell(plan, layout, cells, results)
        if not cells:
            print("every selected cell is finished")
            return table(plan, layout, [], results)
        print(f"next cell: {cells[0].data_name}/{cells[0].name}", flush=True)
    stages = ("data", "grasp", "train", "eval", "table")
    last = stages.index(args.stage)
    record(plan, layout, cells, os.cpu_count() or 1)
    if last >= 1:
        pretrain(plan, layout, cells, os.cpu_count() or 1)
    if last >= 2:
        in_parallel(lambda cell, t: train_cell(plan, layout, cell, t), cells, args.jobs)
    if last >= 3:

        def evaluate_and_write(job: EvalJob, threads: int) -> None:
            evaluate_job(plan, layout, job, threads)
            if last >= 4 and args.jobs == 1:  # each row persists the moment it exists
                write_table(table(plan, layout, cells, results), results)

        in_parallel(evaluate_and_write, eval_jobs(plan, cells), args.jobs)
    payload = table(plan, layout, cells, results)
    if last >= 4:
        write_table(payload, results)
        print_table(payload)
        threads = max(1, (os.cpu_count() or 1) // args.jobs)
        print(f"threads per job: {threads}; wrote {results}")
    return payload


def next_cell(plan: Plan, layout: Layout, cells: list[Cell], results: Path) -> list[Cell]:
    """The first of ``cells`` (plan order) with an evaluation neither on disk nor committed."""
    for cell, state in zip(cells, progress(plan, layout, cells, results), strict=True):
        if state["evaluations"] < state["evaluations_planned"]:
            return [cell]
    return []


def write_table(payload: dict[str, Any], results: Path) -> None:
    """The results file and, when it has rows, its plot beside it."""
    results.parent.mkdir(parents=True, exist_ok=True)
    write_json(results, payload)
    if payload["rows"]:
        plot(payload, results.with_suffix(".png"))


if __name__ == "__main__":
    run_main(main)
