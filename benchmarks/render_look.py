"""What a frame's look costs: shadow-map sizes and the fast look against the scene's own look.

Renders the same states (every ``--every``-th step of one scripted demo per ALOHA task, top
camera, 480x640) with the scene's own look (its 4096 shadow map) and with each candidate
``RenderConfig``, interleaved state by state so drift hits every configuration alike. Reports
the median milliseconds per frame (llvmpipe rasterising in the calling thread, as each of the
two recording workers of a 2-core machine does) and the PSNR of the frames against the scene's
own (over all frames, and the worst frame). Prints a table, writes
``benchmarks/results/render_look.{json,png}``.

    python -m benchmarks.render_look [--every 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "0")  # a recording worker's share of 2 cores (data/generate.py)

import numpy as np

from aloha_gpa import envs
from aloha_gpa.data.chunk.generate import rollout_scripted
from aloha_gpa.envs import EnvConfig, RenderConfig
from benchmarks.common import RESULTS_DIR, machine, write_result

REFERENCE = "scene (4096)"
"""The look every other is compared with: the scene's own shadow map."""
LOOKS: dict[str, RenderConfig] = {
    REFERENCE: RenderConfig(shadow_size=None),
    "shadow 2048": RenderConfig(shadow_size=2048),
    "shadow 1024 (default)": RenderConfig(),
    "shadow 512": RenderConfig(shadow_size=512),
    "shadow 256": RenderConfig(shadow_size=256),
    "no shadows": RenderConfig(shadows=False),
    "no multisampling": RenderConfig(multisampling=False),
    "fast": RenderConfig.fast(),
}


def demo_states(task: str, every: int) -> list[np.ndarray]:
    """Physics states of every ``every``-th step of seed 0's scripted demo of ``task``."""
    config = EnvConfig(task, cameras=())
    rollout = rollout_scripted(config, seed=0)
    env = envs.make(config)
    env.task.random.seed(0)
    env.reset()
    states = []
    for step, action in enumerate(rollout.actions):
        if step % every == 0:
            states.append(env.physics.get_state().copy())
        env.step(action)
    return states


def psnr(frames: np.ndarray, reference: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of uint8 images (inf when equal)."""
    error = np.mean((frames.astype(np.float64) - reference.astype(np.float64)) ** 2)
    return float("inf") if error == 0 else float(10 * np.log10(255.0**2 / error))


def render_states(task: str, states: list[np.ndarray], repeats: int) -> dict[str, dict]:
    """{look: {"frames": (N, H, W, 3), "ms": [...]}} with the looks interleaved per state."""
    scenes = {name: envs.make(EnvConfig(task, render=look)) for name, look in LOOKS.items()}
    for env in scenes.values():  # the GL context and shadow map are made on the first render
        env.task.camera_rig(env.physics).render(env.physics.data.ptr)
    results = {name: {"frames": [], "ms": []} for name in LOOKS}
    for state in states:
        for name, env in scenes.items():
            physics = env.physics
            with physics.reset_context():
                physics.set_state(state)
            rig = env.task.camera_rig(physics)
            for _ in range(repeats):
                start = time.perf_counter()
                image = rig.render(physics.data.ptr)["top"]
                results[name]["ms"].append(1000 * (time.perf_counter() - start))
            results[name]["frames"].append(image)
    for env in scenes.values():
        env.task.camera_rig(env.physics).close()
    return {name: {"frames": np.stack(r["frames"]), "ms": r["ms"]} for name, r in results.items()}


def measure(tasks: list[str], every: int, repeats: int) -> list[dict]:
    """One row per look: median ms per frame, PSNR against the scene's look (all frames, worst)."""
    per_task = [render_states(task, demo_states(task, every), repeats) for task in tasks]
    reference = np.concatenate([rendered[REFERENCE]["frames"] for rendered in per_task])
    rows = []
    for name, look in LOOKS.items():
        frames = np.concatenate([rendered[name]["frames"] for rendered in per_task])
        ms = [t for rendered in per_task for t in rendered[name]["ms"]]
        rows.append(
            {
                "look": name,
                "render": dataclasses.asdict(look),
                "frames": len(frames),
                "ms_per_frame": float(np.median(ms)),
                "psnr_db": psnr(frames, reference),
                "worst_frame_psnr_db": min(map(psnr, frames, reference)),
            }
        )
    return [{**row, "speedup": rows[0]["ms_per_frame"] / row["ms_per_frame"]} for row in rows]


def plot(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.5, 4))
    for index, row in enumerate(rows[1:]):
        axes.scatter(row["ms_per_frame"], row["psnr_db"])
        offset = (4, 4) if index % 2 == 0 else (4, -11)  # neighbours' labels on alternate sides
        axes.annotate(
            row["look"],
            (row["ms_per_frame"], row["psnr_db"]),
            fontsize=8,
            xytext=offset,
            textcoords="offset points",
        )
    axes.axvline(rows[0]["ms_per_frame"], color="grey", linestyle=":", label="scene's own look")
    axes.axhline(40, color="grey", linestyle="--", linewidth=0.8, label="40 dB")
    axes.set_xlabel("ms per 480x640 frame (one thread)")
    axes.set_ylabel("PSNR against the scene's look (dB)")
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["transfer_cube", "insertion"])
    parser.add_argument("--every", type=int, default=40, help="render every N-th step of the demo")
    parser.add_argument("--repeats", type=int, default=3, help="timed renders per state and look")
    args = parser.parse_args()
    rows = measure(args.tasks, args.every, args.repeats)
    print(f"{'look':<22} {'ms/frame':>9} {'speedup':>8} {'PSNR dB':>8} {'worst dB':>9}")
    for r in rows:
        print(
            f"{r['look']:<22} {r['ms_per_frame']:>9.1f} {r['speedup']:>7.2f}x {r['psnr_db']:>8.1f} "
            f"{r['worst_frame_psnr_db']:>9.1f}"
        )
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores; {rows[0]['frames']} frames x {args.repeats}")
    payload = {"machine": info, "tasks": args.tasks, "every": args.every, "repeats": args.repeats}
    payload["rows"] = rows
    path = write_result("render_look", payload)
    plot(rows, RESULTS_DIR / "render_look.png")
    print(f"wrote {path} and {RESULTS_DIR / 'render_look.png'}")


if __name__ == "__main__":
    main()
