"""Batch-1 latency of ``select_action`` with a fresh chunk each call, for the four policies.

Paper-size hyper-parameters (ACT's: d 512, 8 heads, FFN 3200, 4 encoder layers, 1 decoder layer,
k = 100; RAM with 4 layers), ``top`` camera at 480x640 (and 4 cameras with ``--cameras 4``),
fp32 and bf16 autocast, all in one process, side by side. Prints a table and writes
``benchmarks/results/policy_fps.json``.

    python benchmarks/policy_fps.py [--iterations 10] [--threads 2] [--cameras 1 4]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from aloha_gpa.data.stats import Normalizer
from aloha_gpa.models import POLICY_NAMES, InferenceConfig, PolicyConfig, build_policy
from aloha_gpa.models.act import ACTConfig
from aloha_gpa.models.gpa import GraspPoseDetector
from common import machine, write_json

CAMERA_NAMES = ("top", "angle", "left_wrist", "right_wrist")


def latency(policy, obs, iterations: int) -> list[float]:
    """Seconds per select_action, each with a fresh chunk (the queue is reset)."""
    for _ in range(2):  # warm-up
        policy.reset()
        policy.select_action(obs)
    times = []
    for _ in range(iterations):
        policy.reset()
        start = time.perf_counter()
        policy.select_action(obs)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--cameras", type=int, nargs="+", default=[1])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for n_cameras in args.cameras:
        cameras = CAMERA_NAMES[:n_cameras]
        obs = {
            "images": torch.randint(0, 256, (1, n_cameras, 3, 480, 640), dtype=torch.uint8),
            "qpos": torch.zeros(1, 14),
        }
        for bf16 in (False, True):
            for name in POLICY_NAMES:
                torch.manual_seed(0)
                config = PolicyConfig(act=ACTConfig(cameras=cameras), inference=InferenceConfig(bf16=bf16))
                detector = GraspPoseDetector(n_cameras) if name.startswith("gpa_") else None
                policy = build_policy(name, config, Normalizer(), detector).eval()
                times = latency(policy, obs, args.iterations)
                median = statistics.median(times)
                p95 = sorted(times)[max(0, round(0.95 * len(times)) - 1)]
                row = {"policy": name, "cameras": n_cameras, "bf16": bf16, "median_ms": 1e3 * median}
                rows.append({**row, "p95_ms": 1e3 * p95, "fps": 1.0 / median})
                r = rows[-1]
                print(
                    f"{name:<8} cams {n_cameras} {'bf16' if bf16 else 'fp32'}  "
                    f"median {r['median_ms']:7.1f} ms  p95 {r['p95_ms']:7.1f} ms  {r['fps']:6.1f} FPS",
                    flush=True,
                )
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, {args.threads} torch threads, batch 1")
    print(f"wrote {write_json('policy_fps', {'machine': info, 'threads': args.threads, 'rows': rows})}")


if __name__ == "__main__":
    main()
