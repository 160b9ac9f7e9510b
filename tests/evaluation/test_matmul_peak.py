"""The matmul roof stays a matter of seconds where a dtype is slow (bf16 emulated on AVX2)."""

import torch

from aloha_gpa.evaluation import speed


def test_a_slow_dtype_gets_smaller_matrices(monkeypatch):
    sizes = []
    real_randn = torch.randn
    monkeypatch.setattr(speed, "_matmul_seconds", lambda dtype, size: 0.5)  # as emulated bf16 at 256
    monkeypatch.setattr(torch, "randn", lambda *shape: sizes.append(shape) or real_randn(*shape))
    assert speed.matmul_peak(torch.float32, size=2048, iterations=2, budget_s=1.0) > 0
    assert sizes == [(256, 256), (256, 256)]  # 2048 would have taken ~256 s


def test_a_fast_dtype_keeps_the_full_size(monkeypatch):
    sizes = []
    real_randn = torch.randn
    monkeypatch.setattr(speed, "_matmul_seconds", lambda dtype, size: 1e-4)
    monkeypatch.setattr(torch, "randn", lambda *shape: sizes.append(shape) or real_randn(*shape))
    assert speed.matmul_peak(torch.float32, size=512, iterations=1) > 0
    assert sizes == [(512, 512), (512, 512)]
