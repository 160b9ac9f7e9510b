"""The matmul roof stays a matter of seconds where a dtype is slow (bf16 emulated on AVX2)."""

import torch

from aloha_gpa.evaluation import timing


def timed_sizes(monkeypatch, probe_seconds):
    """The sizes ``matmul_peak`` times, with the 256 probe reporting ``probe_seconds``."""
    sizes, real = [], timing._fastest_matmul

    def fastest(dtype, size, iterations, budget_s, device="cpu"):
        sizes.append(size)
        return probe_seconds if size == 256 else real(dtype, size, iterations, budget_s, device)

    monkeypatch.setattr(timing, "_fastest_matmul", fastest)
    return sizes


def test_a_slow_dtype_gets_smaller_matrices(monkeypatch):
    sizes = timed_sizes(monkeypatch, probe_seconds=0.5)  # as emulated bf16 at 256
    assert timing.matmul_peak(torch.float32, size=2048, iterations=2, budget_s=1.0) > 0
    assert sizes == [256, 256]  # 2048 would have taken ~256 s


def test_a_fast_dtype_keeps_the_full_size(monkeypatch):
    sizes = timed_sizes(monkeypatch, probe_seconds=1e-4)
    assert timing.matmul_peak(torch.float32, size=512, iterations=1) > 0
    assert sizes == [256, 512]
