"""``make demo``: a short tour of the library on the embedded defaults.

For each task it picks the objects up in the end-effector scene (ACT's pick orientation, act2023
physics), reports the reward stage reached, times the joint-space env with the top camera at
480x640, and saves one top-camera frame per task under ``outputs/demo/``. Then it records two
small scripted demonstrations per task (120x160, fast rendering) into ``outputs/demo/<task>``
and prints their summary, as ``aloha-gpa inspect`` does. Later issues extend this into the full
generate -> train -> evaluate loop.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from PIL import Image

from aloha_gpa import envs
from aloha_gpa.cli import main as cli
from aloha_gpa.data.generate import GenerateConfig, generate
from aloha_gpa.envs.motion import MocapDriver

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
    targets = {arm: observation["env_state"][where] for arm, where in arms.items()}
    driver.grasp(targets, depth)
    driver.lift(targets)
    image = env.task.camera_rig(env.physics).render(env.physics.data.ptr)["top"]
    return env.task.progress.max_stage, image


def joint_steps_per_second(task: str, steps: int = 30) -> float:
    """Steps/s of the joint env rendering the top camera at 480x640."""
    env = envs.load(task, seed=0)
    action = env.reset().observation["qpos"]
    start = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description="Tour of the ALOHA environments.")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="folder for frames")
    parser.add_argument("--seed", type=int, default=0, help="seed of the object poses")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    print(f"{'task':<14} {'stage after pick+lift':>22} {'joint env steps/s (top 480x640)':>32}  frame")
    for task in envs.ALL_TASKS:
        stage, image = pick_and_lift(task, args.seed)
        frame = args.out / f"{task}_lifted.png"
        temporary = frame.with_suffix(".tmp.png")
        Image.fromarray(image).save(temporary)
        temporary.replace(frame)
        print(f"{task:<14} {stage:>22} {joint_steps_per_second(task):>32.1f}  {frame}")
    print("gymnasium ids:", ", ".join(envs.GYM_IDS.values()))

    folders = []
    for task in envs.ALL_TASKS:
        folder = args.out / task
        config = GenerateConfig(
            task=task, out=folder, episodes=2, image_size=(120, 160), fast_render=True, seed=args.seed
        )
        generate(config)
        folders.append(str(folder))
    print("\nrecorded demonstrations (aloha-gpa inspect):")
    cli(["inspect", *folders])


if __name__ == "__main__":
    main()
