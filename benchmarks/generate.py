"""Demonstrations per minute at 480x640: 1 and 2 workers; the scene's own, default and fast looks.

Each configuration records ``--episodes`` transfer-cube demos (top camera, 50 Hz, lzf) into a
temporary folder from scratch (pool start-up and the scripted search included) and reports
demos per minute, the time 50 demos would take at that rate, and the peak resident memory of a
recording worker. Prints a table, writes ``benchmarks/results/generate.{json,png}``.

    python -m benchmarks.generate [--episodes 4]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from aloha_gpa.data.chunk.generate import GenerateConfig, generate
from aloha_gpa.envs import EnvConfig, RenderConfig
from benchmarks.common import RESULTS_DIR, machine, write_result

LOOKS = {
    "scene": RenderConfig(shadow_size=None),  # the scene's 4096 shadow map
    "default": RenderConfig(),
    "fast": RenderConfig.fast(),
}


def measure(episodes: int, workers: int, look: str) -> dict:
    with tempfile.TemporaryDirectory() as out:
        env = EnvConfig("transfer_cube", render=LOOKS[look])
        config = GenerateConfig(env=env, out=out, episodes=episodes, workers=workers)
        start = time.perf_counter()
        manifest = generate(config, show_progress=False)
        seconds = time.perf_counter() - start
    per_minute = 60 * episodes / seconds
    return {
        "workers": workers,
        "render": look,
        "episodes": episodes,
        "seconds": seconds,
        "demos_per_minute": per_minute,
        "minutes_for_50": 50 / per_minute,
        "peak_rss_mb_per_worker": manifest["timings"]["peak_rss_mb_per_worker"],
    }


def plot(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6, 3.5))
    labels = [f"{r['workers']} worker{'s' if r['workers'] > 1 else ''}\n{r['render']}" for r in rows]
    axes.bar(labels, [r["demos_per_minute"] for r in rows])
    axes.set_ylabel("demos / minute (480x640, 50 Hz)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4, help="demos per configuration")
    args = parser.parse_args()
    rows = [measure(args.episodes, workers, look) for look in LOOKS for workers in (1, 2)]
    print(f"{'workers':>7} {'render':<8} {'demos/min':>10} {'min for 50':>11} {'peak MB/worker':>15}")
    for r in rows:
        print(
            f"{r['workers']:>7} {r['render']:<8} {r['demos_per_minute']:>10.2f} {r['minutes_for_50']:>11.1f} "
            f"{r['peak_rss_mb_per_worker']:>15.0f}"
        )
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores; {args.episodes} demos per configuration")
    path = write_result("generate", {"machine": info, "rows": rows})
    plot(rows, RESULTS_DIR / "generate.png")
    print(f"wrote {path} and {RESULTS_DIR / 'generate.png'}")


if __name__ == "__main__":
    main()
