"""``make demo``: the whole loop on a small embedded default, in a few minutes on two cores.

1. A tour of both tasks: the end-effector scene picks the objects up (ACT's pick, act2023
   physics), a top-camera frame per task is saved, and the joint env is timed at 480x640.
2. ``aloha-gpa generate``: a few scripted transfer-cube demos at 60x80 (fast rendering).
3. ``aloha-gpa pretrain-grasp`` and ``aloha-gpa train`` for ``act`` and ``gpa_ram`` with the
   ``smoke`` preset (tens of steps: the point is the plumbing, not the success rate).
4. ``aloha-gpa eval`` of both on a few episodes; the ``gpa_ram`` rollouts go to a rerun recording.
5. ``aloha-gpa fps``: paper-size ``act`` vs ``gpa_ram`` at 480x640, fp32 and bf16.

Every step is the CLI command a user would type; the commands are printed as they run. Outputs go
to ``outputs/demo/`` (the demos are kept and reused; runs and evaluations are redone).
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
from aloha_gpa.data import schema
from aloha_gpa.envs.aloha.motion import MocapDriver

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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="The generate -> train -> evaluate loop on a small default.")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="first seed of the demonstrations")
    parser.add_argument("--demos", type=int, default=4, help="scripted demonstrations to record")
    parser.add_argument("--steps", type=int, default=30, help="training steps per policy")
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes per policy")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    tour(out, args.seed)

    data, runs, evals = out / "transfer_cube_50hz", out / "runs", out / "eval"
    shutil.rmtree(runs, ignore_errors=True)
    shutil.rmtree(evals, ignore_errors=True)
    run("generate", "--task", "transfer_cube", "--episodes", str(args.demos), "--image-size", "60x80",
        "--fast-render", "--seed", str(args.seed), "--out", str(data))  # fmt: skip
    run("inspect", str(data))
    run("pretrain-grasp", "--data", str(data), "--preset", "smoke", "--out", str(runs / "grasp"))
    for policy in ("act", "gpa_ram"):
        command = ["train", "--policy", policy, "--data", str(data), "--preset", "smoke"]
        command += ["--steps", str(args.steps), "--out", str(runs / policy)]
        if policy.startswith("gpa_"):
            command += ["--grasp-checkpoint", str(runs / "grasp")]
        run(*command)
    recording = out / "gpa_ram_rollouts.rrd"
    for policy in ("act", "gpa_ram"):
        command = ["eval", "--checkpoint", str(runs / policy), "--episodes", str(args.episodes)]
        command += ["--out", str(evals / policy)]
        if policy == "gpa_ram":
            command += ["--rerun", str(recording)]
        run(*command)
    run("fps", "--policies", "act", "gpa_ram", "--iterations", "5")

    print(f"\ndone in {(time.perf_counter() - started) / 60:.1f} min. Outputs:")
    print(f"  frames of the tour      {out}/<task>_lifted.png")
    print(f"  demonstrations          {data}/episode_*.hdf5 (+ manifest.json)")
    print(f"  grasp detector          {runs / 'grasp'}")
    print(f"  training runs           {runs}/{{act,gpa_ram}} (checkpoints/, metrics.jsonl, loss_curve.png)")
    print(f"  evaluations             {evals}/{{act,gpa_ram}}/eval_info.json")
    print(f"  rerun recording         {recording} (open with: rerun {recording})")
    print(f"  a demo in the viewer:   aloha-gpa view {data / schema.episode_filename(0)}")


if __name__ == "__main__":
    main()
