"""Inference speed of the policies: batch-1 latency of ``select_action`` with a fresh chunk per
call, the matmul/conv FLOPs of one chunk, and this device's measured matmul peak.

Used by ``aloha-gpa fps`` (``cli.speed``) and ``benchmarks/policy_fps.py``. Latency is the median
(and p95) over ``iterations`` calls after two warm-up calls, each call after ``reset()`` so it
predicts a chunk.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
import torch._dynamo
from torch.utils.flop_counter import FlopCounterMode

from aloha_gpa import batch as keys
from aloha_gpa.envs.aloha.constants import ACTION_SIZES, STATE_SIZE
from aloha_gpa.evaluation.timing import Latency, interleaved_latencies, time_calls
from aloha_gpa.models import ACTConfig, InferenceConfig, Normalizer, Policy, PolicyConfig, build_policy
from aloha_gpa.models.chunk.gpa import GraspPoseDetector

CAMERA_ORDER = ("top", "angle", "left_wrist", "right_wrist")
"""ALOHA cameras used for 1..4-camera measurements, in this order."""


def random_observation(
    n_cameras: int, input_size: tuple[int, int], device: torch.device | str = "cpu"
) -> dict[str, torch.Tensor]:
    """A batch-1 observation of random pixels and a zero qpos (ALOHA's sizes)."""
    generator = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (1, n_cameras, 3, *input_size), dtype=torch.uint8, generator=generator)
    return {keys.IMAGES: images.to(device), keys.QPOS: torch.zeros(1, STATE_SIZE, device=device)}


def benchmark_policy(
    name: str,
    *,
    n_cameras: int = 1,
    input_size: tuple[int, int] = (480, 640),
    bf16: bool = False,
    act: ACTConfig | None = None,
    ram_mixer: str = "mamba",
    device: torch.device | str = "cpu",
    seed: int = 0,
    compile: bool = False,
) -> Policy:
    """A randomly initialised policy for ALOHA's joint mode (paper-size ACT by default), for speed
    measurements; the same ``seed`` gives the same weights, compiled or not."""
    if not 1 <= n_cameras <= len(CAMERA_ORDER):
        raise ValueError(f"n_cameras: expected 1..{len(CAMERA_ORDER)}, got {n_cameras}")
    torch.manual_seed(seed)
    sizes = {"state_size": STATE_SIZE, "action_size": ACTION_SIZES["joint"]}
    act = dataclasses.replace(act or ACTConfig(**sizes), cameras=CAMERA_ORDER[:n_cameras])
    inference = InferenceConfig(bf16=bf16, compile=compile)
    config = PolicyConfig(act=act, inference=inference, ram_mixer=ram_mixer)
    detector = GraspPoseDetector(n_cameras) if name.startswith("gpa_") else None
    normalizer = Normalizer.identity(act.state_size, act.action_size)
    return build_policy(name, config, normalizer, detector).to(device).eval()


def chunk_latency(policy: Policy, obs: dict[str, torch.Tensor], iterations: int) -> Latency:
    """Latency of ``select_action`` when it has to predict a new chunk."""
    with torch.inference_mode():
        return time_calls(_chunk_call(policy, obs), iterations)


def chunk_flops(policy: Policy, obs: dict[str, torch.Tensor]) -> int:
    """Matmul / convolution / attention FLOPs of one chunk prediction (elementwise ops not counted)."""
    counter = FlopCounterMode(display=False)
    with counter:  # no inference_mode: the counter's module hooks need autograd-aware tensors
        policy.predict_action_chunk(obs)
    return counter.get_total_flops()


@dataclass(frozen=True)
class SpeedSetting:
    """What the rows of one measurement share: camera counts, image size, model size (``None``:
    paper-size ACT), RAM mixer, timed calls and device."""

    cameras: Sequence[int] = (1,)
    input_size: tuple[int, int] = (480, 640)
    act: ACTConfig | None = None
    ram_mixer: str = "mamba"
    iterations: int = 10
    device: torch.device | str = "cpu"

    def policy(self, name: str, n_cameras: int, precision: str, compile: bool = False) -> Policy:
        """:func:`benchmark_policy` at this setting."""
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"precision: {precision!r}; allowed: ['fp32', 'bf16']")
        return benchmark_policy(
            name,
            n_cameras=n_cameras,
            input_size=self.input_size,
            bf16=precision == "bf16",
            act=self.act,
            ram_mixer=self.ram_mixer,
            device=self.device,
            compile=compile,
        )


def fps_rows(
    policies: Sequence[str],
    setting: SpeedSetting = SpeedSetting(),
    precisions: Sequence[str] = ("fp32", "bf16"),
    show: bool = True,
) -> list[dict]:
    """One row per (cameras, precision, policy): latency, FPS and FLOPs per chunk."""
    rows = []
    for n_cameras in setting.cameras:
        obs = random_observation(n_cameras, setting.input_size, setting.device)
        for precision in precisions:
            for name in policies:
                policy = setting.policy(name, n_cameras, precision)
                latency = chunk_latency(policy, obs, setting.iterations)
                row = {
                    "policy": name,
                    "cameras": n_cameras,
                    "precision": precision,
                    "median_ms": 1e3 * latency.median_s,
                    "p95_ms": 1e3 * latency.p95_s,
                    "fps": latency.fps,
                    "gflop_per_chunk": chunk_flops(policy, obs) / 1e9,
                }
                rows.append(row)
                if show:
                    print(format_row(row), flush=True)
    return rows


def compiled_rows(
    policies: Sequence[str],
    setting: SpeedSetting = SpeedSetting(),
    precisions: Sequence[str] = ("bf16",),
    show: bool = True,
) -> list[dict]:
    """Eager against compiled (``InferenceConfig(compile=True)``) chunk latency of each policy,
    the same weights, timed in turns (A B A B); with the first compiled call's seconds (the
    compilation, from an empty compile cache) and the largest difference between the chunks."""
    rows = []
    for n_cameras, precision, name in itertools.product(setting.cameras, precisions, policies):
        torch._dynamo.reset()
        obs = random_observation(n_cameras, setting.input_size, setting.device)
        eager, compiled = (setting.policy(name, n_cameras, precision, flag) for flag in (False, True))
        with torch.inference_mode():
            start = time.perf_counter()
            compiled_chunk = compiled.predict_action_chunk(obs)
            compile_s = time.perf_counter() - start
            difference = (compiled_chunk - eager.predict_action_chunk(obs)).abs().max().item()
        calls = {"eager": _chunk_call(eager, obs), "compiled": _chunk_call(compiled, obs)}
        with torch.inference_mode():
            latency = interleaved_latencies(calls, setting.iterations)
        row = {"policy": name, "cameras": n_cameras, "precision": precision}
        row.update({f"{mode}_ms": 1e3 * latency[mode].median_s for mode in calls})
        row.update(speedup=row["eager_ms"] / row["compiled_ms"], compile_s=compile_s)
        row["max_difference"] = difference
        rows.append(row)
        if show:
            print(format_compiled_row(row), flush=True)
    return rows


def _chunk_call(policy: Policy, obs: dict[str, torch.Tensor]) -> Callable[[], None]:
    """``select_action`` after ``reset()``: a call that predicts a fresh chunk."""

    def call() -> None:
        policy.reset()
        policy.select_action(obs)

    return call


def format_compiled_row(row: dict) -> str:
    return (
        f"{row['policy']:<14} cams {row['cameras']} {row['precision']}  eager {row['eager_ms']:8.1f} ms  "
        f"compiled {row['compiled_ms']:8.1f} ms  {row['speedup']:4.2f}x  "
        f"(compiling took {row['compile_s']:.0f} s; chunks differ by at most {row['max_difference']:.1e})"
    )


def format_row(row: dict) -> str:
    return (
        f"{row['policy']:<14} cams {row['cameras']} {row['precision']}  median {row['median_ms']:8.1f} ms  "
        f"p95 {row['p95_ms']:8.1f} ms  {row['fps']:6.1f} FPS  {row['gflop_per_chunk']:6.1f} GFLOP/chunk"
    )
