"""Inference speed of the keyframe policies: batch-1 latency of one keyframe prediction.

One prediction is the whole of ``KeyframePolicy.predict``: both renders, both stages, both
decodes and the heads, on a random cloud of the preset's point count inside the workspace cube.
Used by ``aloha-gpa fps --policies rvt2 c2f_ram`` and ``benchmarks/policy_fps.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import torch
from torch.utils.flop_counter import FlopCounterMode

from aloha_gpa.evaluation.timing import interleaved_latencies
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector, detector_config
from aloha_gpa.models.keyframe.policy import KeyframePolicy, is_gpa, keyframe_config
from aloha_gpa.training.config import preset_keyframe_model


def random_keyframe_batch(config: KeyframeConfig, device: torch.device | str = "cpu") -> dict:
    """A batch-1 input: ``max_points`` uniform points in the bounds with random colours."""
    generator = torch.Generator().manual_seed(0)
    low, high = torch.tensor(config.bounds[:3]), torch.tensor(config.bounds[3:])
    points = low + (high - low) * torch.rand(1, config.max_points, 3, generator=generator)
    return {
        "points": points.to(device),
        "colors": torch.rand(1, config.max_points, 3, generator=generator).to(device),
        "mask": torch.ones(1, config.max_points, dtype=torch.bool, device=device),
        "proprio": torch.zeros(1, 4, device=device),
        "description": ["put the red block on the green one"],
    }


def benchmark_keyframe_policy(
    network: str, preset: str, *, bf16: bool = False, device: torch.device | str = "cpu", seed: int = 0
) -> KeyframePolicy:
    """A randomly initialised keyframe policy of ``preset``'s sizes, in eval mode on ``device``."""
    torch.manual_seed(seed)
    sizes = preset_keyframe_model(preset)
    config = keyframe_config(network, **sizes)
    grasp = KeyframeGraspDetector(detector_config(config)).frozen_stage() if is_gpa(network) else None
    return KeyframePolicy(network, config, bf16=bf16, grasp=grasp).to(device).eval()


def keyframe_fps_rows(
    policies: Sequence[str],
    *,
    presets: Sequence[str] = ("paper", "cpu"),
    precisions: Sequence[str] = ("fp32", "bf16"),
    iterations: int = 10,
    device: torch.device | str = "cpu",
    show: bool = True,
) -> list[dict]:
    """One row per (preset, precision, policy): latency, FPS and FLOPs of one keyframe prediction;
    the policies of one preset and precision are timed in turns (:func:`interleaved_latencies`)."""
    rows = []
    for preset in presets:
        for precision in precisions:
            if precision not in ("fp32", "bf16"):
                raise ValueError(f"precision: {precision!r}; allowed: ['fp32', 'bf16']")
            built = {
                name: benchmark_keyframe_policy(name, preset, bf16=precision == "bf16", device=device)
                for name in policies
            }
            batches = {name: random_keyframe_batch(policy.config, device) for name, policy in built.items()}
            calls = {name: partial(built[name].predict, batches[name]) for name in built}
            with torch.inference_mode():
                latencies = interleaved_latencies(calls, iterations)
            for name, policy in built.items():
                counter = FlopCounterMode(display=False)
                with counter:
                    policy.predict(batches[name])
                latency = latencies[name]
                row = {
                    "policy": name,
                    "preset": preset,
                    "precision": precision,
                    "resolution": policy.config.resolution,
                    "points": policy.config.max_points,
                    "median_ms": 1e3 * latency.median_s,
                    "p95_ms": 1e3 * latency.p95_s,
                    "fps": latency.fps,
                    "gflop_per_prediction": counter.get_total_flops() / 1e9,
                }
                rows.append(row)
                if show:
                    print(format_keyframe_row(row), flush=True)
    return rows


def format_keyframe_row(row: dict) -> str:
    return (
        f"{row['policy']:<12} {row['preset']:<6} {row['resolution']:>3} px {row['points']:>6} points "
        f"{row['precision']}  median {row['median_ms']:8.1f} ms  p95 {row['p95_ms']:8.1f} ms  "
        f"{row['fps']:6.1f} FPS  {row['gflop_per_prediction']:6.1f} GFLOP/prediction"
    )
