"""Steps per second of our joint-space env beside gym-aloha's, in one process and run.

For each task: our env with the ``top`` camera at 480x640 and gym-aloha's env (which renders
three 480x640 cameras every step), both with the scenes' default rendering and with shadows and
multisampling off. Prints a table, writes ``benchmarks/results/env_step.json`` and a PNG plot.

    python -m benchmarks.env_step [--steps 40] [--warmup 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium
import numpy as np

from aloha_gpa import envs
from aloha_gpa.envs import RenderConfig
from benchmarks.common import RESULTS_DIR, machine, write_result

GYM_ALOHA_IDS = {
    "transfer_cube": "gym_aloha/AlohaTransferCube-v0",
    "insertion": "gym_aloha/AlohaInsertion-v0",
}


def time_steps(step, action, steps: int, warmup: int) -> float:
    """Median wall time (s) of one ``step(action)`` after ``warmup`` untimed steps."""
    for _ in range(warmup):
        step(action)
    durations = []
    for _ in range(steps):
        start = time.perf_counter()
        step(action)
        durations.append(time.perf_counter() - start)
    return statistics.median(durations)


def ours(task: str, fast: bool, steps: int, warmup: int) -> float:
    env = envs.load(task, cameras=("top",), seed=0, render=RenderConfig.fast() if fast else None)
    action = env.reset().observation["qpos"]
    return time_steps(env.step, action, steps, warmup)


def gym_aloha_env(task: str, fast: bool, steps: int, warmup: int) -> float:
    import gym_aloha  # noqa: F401  (registers gym_aloha/...; imported after aloha_gpa chose EGL)

    env = gymnasium.make(GYM_ALOHA_IDS[task], obs_type="pixels_agent_pos")
    model = env.unwrapped._env.physics.model
    if fast:  # before the first render creates the GL context
        model.vis.quality.offsamples = 0
        model.light_castshadow[:] = 0
    observation, _ = env.reset(seed=0)
    return time_steps(env.step, observation["agent_pos"].copy(), steps, warmup)


def plot(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['task']}\n{r['render']}" for r in rows]
    x = np.arange(len(rows))
    figure, axes = plt.subplots(figsize=(7, 3.5))
    axes.bar(x - 0.2, [r["ours_steps_per_s"] for r in rows], 0.4, label="aloha-gpa (top camera)")
    axes.bar(x + 0.2, [r["gym_aloha_steps_per_s"] for r in rows], 0.4, label="gym-aloha (3 cameras)")
    axes.set_xticks(x, labels)
    axes.set_ylabel("env steps / s (480x640)")
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40, help="timed steps per configuration (>= 30)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed steps before timing")
    args = parser.parse_args()

    rows = []
    for task in envs.ALL_TASKS:
        for fast in (False, True):
            ours_s = ours(task, fast, args.steps, args.warmup)
            theirs_s = gym_aloha_env(task, fast, args.steps, args.warmup)
            rows.append(
                {
                    "task": task,
                    "render": "fast (no shadows, no MSAA)" if fast else "default",
                    "ours_ms": 1e3 * ours_s,
                    "gym_aloha_ms": 1e3 * theirs_s,
                    "ours_steps_per_s": 1.0 / ours_s,
                    "gym_aloha_steps_per_s": 1.0 / theirs_s,
                    "speedup": theirs_s / ours_s,
                }
            )

    header = f"{'task':<14} {'render':<27} {'ours ms':>8} {'gym-aloha ms':>13} {'ours st/s':>10} "
    print(header + f"{'gym-aloha st/s':>15} {'speedup':>8}")
    for r in rows:
        print(
            f"{r['task']:<14} {r['render']:<27} {r['ours_ms']:8.1f} {r['gym_aloha_ms']:13.1f} "
            f"{r['ours_steps_per_s']:10.1f} {r['gym_aloha_steps_per_s']:15.1f} {r['speedup']:7.2f}x"
        )
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores; median of {args.steps} steps after {args.warmup}")
    path = write_result(
        "env_step", {"machine": info, "steps": args.steps, "warmup": args.warmup, "rows": rows}
    )
    plot(rows, RESULTS_DIR / "env_step.png")
    print(f"wrote {path} and {RESULTS_DIR / 'env_step.png'}")


if __name__ == "__main__":
    main()
