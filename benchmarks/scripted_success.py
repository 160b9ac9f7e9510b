"""Success of the scripted demonstrations per task, control rate and physics profile.

For seeds 0..N-1 (no retries): the scripted policy in the ee scene, then its joint-space replay
(what gets recorded). Physics only, no rendering. Prints a table and writes
``benchmarks/results/scripted_success.json``.

    python -m benchmarks.scripted_success [--episodes 50]
"""

from __future__ import annotations

import argparse
import time

from aloha_gpa import envs
from aloha_gpa.data.chunk.generate import rollout_scripted
from aloha_gpa.envs import EnvConfig
from benchmarks.common import machine, write_result

ALOHA = envs.SUITES["aloha"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="seeds 0..N-1 per configuration")
    args = parser.parse_args()
    rows = []
    for physics in ALOHA.physics_profiles:
        for task in ALOHA.tasks:
            last_stage = ALOHA.max_stage(task)
            for hz in ALOHA.control_rates:
                start = time.perf_counter()
                env = EnvConfig(task, control_hz=hz, physics=physics)
                rollouts = [rollout_scripted(env, seed) for seed in range(args.episodes)]
                rows.append(
                    {
                        "physics": physics,
                        "task": task,
                        "control_hz": hz,
                        "episodes": args.episodes,
                        "ee_success": sum(r.ee_max_stage == last_stage for r in rollouts),
                        "replay_success": sum(r.success for r in rollouts),
                        "replay_strict_success": sum(r.strict_success for r in rollouts),
                        "replay_stage_counts": {
                            f">={s}": sum(r.max_stage >= s for r in rollouts)
                            for s in range(1, last_stage + 1)
                        },
                        "failed_seeds": [r.seed for r in rollouts if not r.success],
                        "seconds": time.perf_counter() - start,
                    }
                )
                r = rows[-1]
                print(
                    f"{physics:<8} {task:<14} {hz:>4} Hz  ee {r['ee_success']:>2}/{args.episodes}  "
                    f"replay {r['replay_success']:>2}/{args.episodes}  "
                    f"strict {r['replay_strict_success']:>2}  "
                    f"stages {list(r['replay_stage_counts'].values())}  ({r['seconds']:.0f} s)",
                    flush=True,
                )
    path = write_result("scripted_success", {"machine": machine(), "rows": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
