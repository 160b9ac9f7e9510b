"""``make demo``: a policy that learns, in about six minutes on two cores; ``--quick``: the tour.

Both start with a tour of the two tasks (the end-effector scene picks the objects up, a
top-camera frame per task is saved, the joint env is timed at 480x640). Then:

- default: ``aloha-gpa generate`` 50 transfer-cube demos at 120x160 (fast rendering), ``aloha-gpa
  train`` ``act`` with the ``cpu`` preset for :data:`LEARNING`'s budget, ``aloha-gpa eval`` on 10
  episodes (measured: 8/10 transfers, README);
- ``--quick``: 4 demos at 60x80, ``pretrain-grasp``, ``act`` and ``gpa_ram`` with the ``smoke``
  preset (the plumbing, not a result), evaluation of both (``gpa_ram`` into a rerun recording) and
  ``aloha-gpa fps`` of the paper-size models.

Every step is the CLI command a user would type, printed as it runs. Outputs go to
``outputs/demo/`` (the demos are kept and reused; runs and evaluations are redone).
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import numpy as np
from PIL import Image

from aloha_gpa import batch as keys
from aloha_gpa import envs
from aloha_gpa.cli import main as cli
from aloha_gpa.data import folders
from aloha_gpa.envs.aloha.motion import MocapDriver

LEARNING = {
    "demos": 50,
    "steps": 1000,
    "episodes": 10,
    "train_flags": ("--lr", "3e-4", "--lr-backbone", "3e-4"),
}
"""The default demo's budget: the smallest measured to reach a clearly non-zero success (README)."""

PICKS = {  # task -> ({arm: env_state slice of the object it picks}, pick depth below its centre)
    "transfer_cube": ({"right": slice(0, 3)}, -0.015),
    "insertion": ({"right": slice(0, 3), "left": slice(7, 10)}, -0.03),
}


def pick_and_lift(task: str, seed: int) -> tuple[int, np.ndarray]:
    """Grasp and lift the task's objects; returns the highest stage and the final top image."""
    env = envs.load(task, mode="ee", seed=seed, image_size=(240, 320))
    observation = env.reset().observation
    driver = MocapDriver(env, observation)
    arms, depth = PICKS[task]
    targets = {arm: observation[keys.ENV_STATE][where] for arm, where in arms.items()}
    driver.grasp(targets, depth)
    driver.lift(targets)
    image = env.task.camera_rig(env.physics).render(env.physics.data.ptr)["top"]
    return env.task.progress.max_stage, image


def joint_steps_per_second(task: str, steps: int = 30) -> float:
    """Steps/s of the joint env rendering the top camera at 480x640."""
    env = envs.load(task, seed=0)
    action = env.reset().observation[keys.QPOS]
    start = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    return steps / (time.perf_counter() - start)


def tour(out: Path, seed: int) -> None:
    print(f"{'task':<14} {'stage after pick+lift':>22} {'joint env steps/s (top 480x640)':>32}  frame")
    for task in envs.ALL_TASKS:
        stage, image = pick_and_lift(task, seed)
        frame = out / f"{task}_lifted.png"
        temporary = frame.with_suffix(".tmp.png")
        Image.fromarray(image).save(temporary)
        temporary.replace(frame)
        print(f"{task:<14} {stage:>22} {joint_steps_per_second(task):>32.1f}  {frame}")
    print("gymnasium ids:", ", ".join(envs.GYM_IDS.values()))


def run(*argv: str) -> None:
    """Run one ``aloha-gpa`` command, echoing it; stop the demo if it fails."""
    print(f"\n$ aloha-gpa {' '.join(argv)}", flush=True)
    if cli(list(argv)) != 0:
        raise SystemExit(f"demo: `aloha-gpa {' '.join(argv)}` failed")


def record(data: Path, episodes: int, image_size: str, seed: int, workers: int = 1) -> None:
    """``aloha-gpa generate`` transfer-cube demos with fast rendering (kept and reused if present)."""
    run("generate", "--task", "transfer_cube", "--episodes", str(episodes), "--image-size", image_size,
        "--fast-render", "--workers", str(workers), "--seed", str(seed), "--out", str(data))  # fmt: skip


def quick_tour(args: argparse.Namespace, out: Path) -> list[str]:
    """``--quick``: every stage on a tiny default (smoke preset: the plumbing, not a result)."""
    data, runs, evals = out / "transfer_cube_50hz", out / "runs", out / "eval"
    shutil.rmtree(runs, ignore_errors=True)
    shutil.rmtree(evals, ignore_errors=True)
    record(data, args.demos or 4, "60x80", args.seed)
    run("inspect", str(data))
    run("pretrain-grasp", "--data", str(data), "--preset", "smoke", "--out", str(runs / "grasp"))
    for policy in ("act", "gpa_ram"):
        command = ["train", "--policy", policy, "--data", str(data), "--preset", "smoke"]
        command += ["--steps", str(args.steps or 30), "--out", str(runs / policy)]
        if policy.startswith("gpa_"):
            command += ["--grasp-checkpoint", str(runs / "grasp")]
        run(*command)
    recording = out / "gpa_ram_rollouts.rrd"
    for policy in ("act", "gpa_ram"):
        command = ["eval", "--checkpoint", str(runs / policy), "--episodes", str(args.episodes or 3)]
        command += ["--out", str(evals / policy)]
        if policy == "gpa_ram":
            command += ["--rerun", str(recording)]
        run(*command)
    run("fps", "--policies", "act", "gpa_ram", "--iterations", "5")
    return [
        f"  demonstrations          {data}/episode_*.hdf5 (+ manifest.json)",
        f"  grasp detector          {runs / 'grasp'}",
        f"  training runs           {runs}/{{act,gpa_ram}} (checkpoints/, metrics.jsonl, loss_curve.png)",
        f"  evaluations             {evals}/{{act,gpa_ram}}/eval_info.json",
        f"  rerun recording         {recording} (open with: rerun {recording})",
        f"  a demo in the viewer:   aloha-gpa view {data / folders.episode_filename(0)}",
    ]


def learning_demo(args: argparse.Namespace, out: Path) -> list[str]:
    """The default: ``act`` learns cube transfer from scripted demos and is evaluated."""
    data, run_folder, evals = out / "transfer_cube_50hz_120x160", out / "runs" / "act", out / "eval" / "act"
    shutil.rmtree(run_folder, ignore_errors=True)
    shutil.rmtree(evals, ignore_errors=True)
    record(data, args.demos or LEARNING["demos"], "120x160", args.seed, workers=2)
    command = ["train", "--policy", "act", "--data", str(data), "--preset", "cpu"]
    command += [
        "--steps",
        str(args.steps or LEARNING["steps"]),
        *LEARNING["train_flags"],
        "--out",
        str(run_folder),
    ]
    run(*command)
    episodes = str(args.episodes or LEARNING["episodes"])
    run("eval", "--checkpoint", str(run_folder), "--episodes", episodes, "--out", str(evals))
    return [
        f"  demonstrations          {data}/episode_*.hdf5 (+ manifest.json)",
        f"  training run            {run_folder} (checkpoints/, metrics.jsonl, loss_curve.png)",
        f"  evaluation              {evals}/eval_info.json",
        f"  a demo in the viewer:   aloha-gpa view {data / folders.episode_filename(0)}",
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="The generate -> train -> evaluate loop on a small default.")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    parser.add_argument("--quick", action="store_true", help="the plumbing tour (smoke preset, ~3 min)")
    parser.add_argument("--seed", type=int, default=0, help="first seed of the demonstrations")
    parser.add_argument("--demos", type=int, help="scripted demonstrations to record (default: 50; quick: 4)")
    parser.add_argument(
        "--steps", type=int, help="training steps per policy (default: see LEARNING; quick: 30)"
    )
    parser.add_argument("--episodes", type=int, help="evaluation episodes per policy (default: 10; quick: 3)")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    tour(out, args.seed)
    outputs = (quick_tour if args.quick else learning_demo)(args, out)
    print(f"\ndone in {(time.perf_counter() - started) / 60:.1f} min. Outputs:")
    print(f"  frames of the tour      {out}/<task>_lifted.png")
    print("\n".join(outputs))


if __name__ == "__main__":
    main()
