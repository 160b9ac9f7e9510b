"""The Panda keyframe suite, measured per task: scripted success, recording speed, step and render times.

For every task (or ``--tasks``):
- scripted success on seeds 0..N-1 with variation ``seed mod count`` (all variations), physics only,
  with the share of demos whose PerAct-heuristic keyframes equal the script's;
- the label ceiling of every successful script (``evaluation.keyframe_ceiling``): the
  loss-optimal prediction of the training labels of each group of inputs, replayed through the
  keyframe environment, at the ``cpu`` preset's views (64 px), coarse-to-fine and coarse only
  (``c_ram``);
- the keyframe oracle: the first ``--oracle-episodes`` scripted demos replayed through the keyframe
  environment (``aloha-gpa eval --oracle``);
- demos per minute: ``--record-episodes`` demos recorded with the default settings (4 cameras,
  128x128, images every 10th frame and at keyframes) on ``--workers`` processes;
- keyframe-environment step time (median over the oracle's steps, without images) and render
  time per camera (RGB + depth, median of 20 frames each).
Prints a table, writes ``benchmarks/results/panda_suite.json`` and ``panda_suite.png``. Each row
carries the machine and date it was measured on; a run of some ``--tasks`` replaces their rows and
keeps the other tasks' rows of the committed file.

    python -m benchmarks.panda_suite [--seeds 100] [--oracle-episodes 25] [--record-episodes 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from aloha_gpa import envs
from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes
from aloha_gpa.data.keyframe.heuristic import discover_keyframes
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.envs.panda.keyframe_env import KeyframeEnv
from aloha_gpa.envs.panda.scripted import run_script
from aloha_gpa.evaluation.keyframe.ceiling import ScriptTimeline, ceiling_replay
from aloha_gpa.evaluation.keyframe.oracle import keyframe_oracle
from aloha_gpa.models.keyframe.policy import keyframe_config
from aloha_gpa.training.config import preset_keyframe_model
from benchmarks.common import RESULTS_DIR, earlier_results, machine, merge_rows, today, write_result

PANDA = envs.SUITES["panda"]


CEILING_VIEWS = {
    "ceiling": keyframe_config("rvt2", **preset_keyframe_model("cpu")),
    "ceiling_coarse_only": keyframe_config("c_ram", **preset_keyframe_model("cpu")),
}
"""The label ceiling's policy views: the cpu preset's coarse-to-fine pipeline, and its coarse stage alone."""


def scripted(task: str, seeds: int) -> dict:
    """Scripted success, keyframe agreement and label ceilings over seeds 0..seeds-1, all
    variations cycled."""
    env, replay_env = envs.load(task, cameras=()), KeyframeEnv(task, cameras=())
    count = PANDA.variation_count(task)
    successes, matches, keyframes, failures, start = 0, 0, [], {}, time.perf_counter()
    ceilings: dict[str, list[bool]] = {name: [] for name in CEILING_VIEWS}
    for seed in range(seeds):
        velocities, gripper = [], []

        def keep(time_step, velocities=velocities, gripper=gripper) -> None:
            velocities.append(time_step.observation["joint_velocities"])
            gripper.append(time_step.observation["gripper_open"][0])

        result = run_script(env, seed, variation=seed % count, on_step=keep, on_reset=keep)
        successes += result.success
        matches += discover_keyframes(np.array(velocities), np.array(gripper)) == result.keyframe_steps
        keyframes.append(len(result.keyframe_steps))
        if not result.success:
            failures[seed] = result.failure or "success test false at the end"
            continue
        timeline = ScriptTimeline.of(result)
        for name, config in CEILING_VIEWS.items():
            settings = {"index": seed, "seed": seed, "variation": seed % count}
            ceilings[name].append(ceiling_replay(replay_env, timeline, config, **settings).success)
    replay_env.close()
    return {
        **{name: {"successes": sum(done), "demos": len(done)} for name, done in ceilings.items()},
        "seeds": seeds,
        "success": successes,
        "keyframes_match": matches,
        "keyframes": [min(keyframes), max(keyframes)],
        "failures": failures,
        "seconds_per_demo": (time.perf_counter() - start) / seeds,
    }


def recording(task: str, episodes: int, workers: int) -> dict:
    """Demos per minute recorded with the default settings."""
    with tempfile.TemporaryDirectory() as folder:
        config = KeyframeGenerateConfig(
            EnvConfig(task, render=RenderConfig.fast()), Path(folder), episodes=episodes, workers=workers
        )
        start = time.perf_counter()
        generate_keyframes(config, show_progress=False)
        seconds = time.perf_counter() - start
        size = sum(p.stat().st_size for p in Path(folder).glob("episode_*.hdf5"))
    return {
        "episodes": episodes,
        "workers": workers,
        "seconds": seconds,
        "demos_per_minute": 60 * episodes / seconds,
        "mb_per_demo": size / episodes / 1e6,
    }


def render_times(task: str, frames: int = 20) -> dict[str, float]:
    """Median ms per camera of RGB + depth at 128x128 (fast look)."""
    env = KeyframeEnv(task, render=RenderConfig.fast())
    env.reset(seed=0)
    physics, rig = env.dm_control_env.physics, None
    times: dict[str, float] = {}
    for camera in env.config.cameras:
        from aloha_gpa.envs.rendering import CameraRig

        rig = CameraRig(physics.model.ptr, (camera,), env.config.image_size, env.config.render)
        samples = []
        for _ in range(frames + 1):
            start = time.perf_counter()
            rig.render(physics.data.ptr)
            rig.render_depth(physics.data.ptr)
            samples.append(time.perf_counter() - start)
        times[camera] = 1000 * float(np.median(samples[1:]))  # the first call makes the GL context
        rig.close()
    env.close()
    return times


def step_time(task: str, episodes: int) -> float:
    """Median seconds per keyframe step (no images) over the oracle's first demos."""
    script_env, env = envs.load(task, cameras=()), KeyframeEnv(task, cameras=())
    count, samples = PANDA.variation_count(task), []
    for seed in range(episodes):
        script = run_script(script_env, seed, variation=seed % count)
        env.reset(seed=seed, options={"variation": seed % count})
        for action in script.keyframe_actions:
            start = time.perf_counter()
            *_, terminated, truncated, _ = env.step(action)
            samples.append(time.perf_counter() - start)
            if terminated or truncated:
                break
    return float(np.median(samples))


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [r["task"] for r in rows]
    x = np.arange(len(tasks))
    figure, axis = plt.subplots(figsize=(10, 4))
    columns = (
        ("scripted_rate", "scripted"),
        ("oracle_rate", "keyframe oracle"),
        ("ceiling_rate", "label ceiling (cpu views)"),
        ("ceiling_coarse_only_rate", "label ceiling, coarse only"),
    )
    for index, (key, label) in enumerate(columns):
        values = [100 * r.get(key, np.nan) for r in rows]
        axis.bar(x + (index - 1.5) * 0.2, values, width=0.2, label=label)
    axis.axhline(95, color="gray", linestyle="--", linewidth=1, label="target 95%")
    axis.set_xticks(x, tasks, rotation=30, ha="right")
    axis.set_ylabel("success (%)")
    axis.set_ylim(0, 105)
    axis.legend(loc="lower right")
    axis.set_title("Panda suite: scripted demos, their keyframe replay and the label ceiling")
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(PANDA.tasks), choices=PANDA.tasks)
    parser.add_argument("--seeds", type=int, default=100, help="scripted seeds per task")
    parser.add_argument("--oracle-episodes", type=int, default=25, help="oracle replays per task")
    parser.add_argument(
        "--record-episodes", type=int, default=20, help="demos recorded per task for the speed"
    )
    parser.add_argument("--workers", type=int, default=2, help="recording processes")
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        row = {"task": task, "variations": PANDA.variation_count(task), **scripted(task, args.seeds)}
        row |= {"machine": machine(), "date": today()}
        oracle = keyframe_oracle(task, episodes=args.oracle_episodes, seed=0, show_progress=False).summary()
        row |= {
            "scripted_rate": row["success"] / row["seeds"],
            **{f"{name}_rate": row[name]["successes"] / row[name]["demos"] for name in CEILING_VIEWS},
            "oracle": oracle,
            "oracle_rate": oracle["rate"],
            "recording": recording(task, args.record_episodes, args.workers),
            "keyframe_step_s": step_time(task, 5),
            "render_ms_per_camera": render_times(task),
        }
        rows.append(row)
        print(
            f"{task:<28} scripted {row['success']:>3}/{row['seeds']}  "
            f"keyframes match {row['keyframes_match']:>3}"
            f"  ceiling {row['ceiling']['successes']:>3}"
            f" (coarse only {row['ceiling_coarse_only']['successes']:>3})"
            f"  oracle {oracle['successes']:>2}/{oracle['episodes']}  "
            f"{row['recording']['demos_per_minute']:.1f} demos/min  step {row['keyframe_step_s']:.2f} s  "
            f"render {np.mean(list(row['render_ms_per_camera'].values())):.1f} ms/camera",
            flush=True,
        )
    earlier = earlier_results(RESULTS_DIR / "panda_suite.json", {}) or {"rows": []}
    kept = [{"machine": earlier.get("machine"), **row} for row in earlier["rows"]]
    merged = merge_rows(kept, rows, key=lambda row: row["task"])
    merged.sort(key=lambda row: PANDA.tasks.index(row["task"]))
    path = write_result("panda_suite", {"args": vars(args), "rows": merged})
    plot(merged, RESULTS_DIR / "panda_suite.png")
    print(f"wrote {path} and {RESULTS_DIR / 'panda_suite.png'}")


if __name__ == "__main__":
    main()
