"""Timing on a shared machine: median / p95 latencies, interleaved A B A B so drift falls on all
alike, and the matmul peak the networks' floors are measured against (both families' speed rows)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Latency:
    """Seconds per call: median and 95th percentile over the timed calls."""

    median_s: float
    p95_s: float

    @property
    def fps(self) -> float:
        return 1.0 / self.median_s

    @classmethod
    def of(cls, times: list[float]) -> Latency:
        """The median and 95th percentile of measured ``times`` (seconds)."""
        ordered = sorted(times)
        return cls(statistics.median(times), ordered[max(0, round(0.95 * len(ordered)) - 1)])


def time_calls(call, iterations: int, warmup: int = 2) -> Latency:
    """Median / p95 wall time of ``call()``, after ``warmup`` untimed calls."""
    if iterations < 1:
        raise ValueError(f"iterations: expected >= 1, got {iterations}")
    for _ in range(warmup):
        call()
    times = []
    for _ in range(iterations):
        start = time.perf_counter()
        call()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return Latency.of(times)


def interleaved_latencies(
    calls: dict[str, Callable[[], object]], iterations: int, warmup: int = 2
) -> dict[str, Latency]:
    """Median / p95 of each call, timed in turns (A B C A B C ...) so drift on a shared machine
    falls on all of them alike."""
    if iterations < 1:
        raise ValueError(f"iterations: expected >= 1, got {iterations}")
    for call in calls.values():
        for _ in range(warmup):
            call()
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(iterations):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            times[name].append(time.perf_counter() - start)
    return {name: Latency.of(values) for name, values in times.items()}


def matmul_peak(
    dtype: torch.dtype,
    size: int = 2048,
    iterations: int = 10,
    budget_s: float = 5.0,
    device: torch.device | str = "cpu",
) -> float:
    """This device's matmul roof in ``dtype``: FLOP/s of the fastest of ``iterations`` square
    ``size`` matmuls (the fastest, not the median: a peak, on a machine that may be shared).

    Where ``dtype`` is slow (bf16 emulated on a CPU without AVX-512 BF16 / AMX: ~1 GFLOP/s) the
    matrices shrink and the runs stop after ``budget_s`` seconds, so the roof still takes seconds.
    On CUDA each matmul is timed to its completion (``size`` 8192 or more reaches a GPU's roof).
    """
    probe = 256
    seconds = _fastest_matmul(dtype, probe, 1, budget_s, device)
    while size > probe and seconds * (size / probe) ** 3 > budget_s / (iterations + 1):
        size //= 2
    return 2 * size**3 / _fastest_matmul(dtype, size, iterations, budget_s, device)


def _fastest_matmul(
    dtype: torch.dtype, size: int, iterations: int, budget_s: float, device: torch.device | str = "cpu"
) -> float:
    """Seconds of the fastest of ``iterations`` square ``size`` matmuls in ``dtype`` on ``device``
    (after one warm-up), stopping early once ``budget_s`` seconds have passed."""
    cuda = torch.device(device).type == "cuda"
    a = torch.randn(size, size).to(device=device, dtype=dtype)
    b = torch.randn(size, size).to(device=device, dtype=dtype)
    a @ b
    fastest, started = float("inf"), time.perf_counter()
    for _ in range(iterations):
        if cuda:
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        a @ b
        if cuda:
            torch.cuda.synchronize(device)
        fastest = min(fastest, time.perf_counter() - start)
        if time.perf_counter() - started > budget_s:
            break
    return fastest
