"""bf16 only where the hardware computes it: emulated bf16 made a training step 15x slower."""

import pytest
import torch

from aloha_gpa import precision
from aloha_gpa.precision import NATIVE, native_bf16, resolve_bf16


@pytest.mark.parametrize(
    ("flags", "native"),
    [
        ({"avx2": True, "avx512_bf16": False, "amx_bf16": False}, False),  # e.g. an AVX2 EPYC
        ({"avx2": True, "avx512_bf16": True, "amx_bf16": False}, True),
        ({"avx2": True, "avx512_bf16": False, "amx_bf16": True}, True),  # a Xeon with AMX
        ({}, False),  # a PyTorch that reports nothing: fp32, the safe choice
    ],
)
def test_a_cpu_computes_bf16_natively_with_avx512_bf16_or_amx(monkeypatch, flags, native):
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: flags)
    assert native_bf16("cpu") is native
    assert resolve_bf16(NATIVE, "cpu") is native


def test_explicit_settings_are_taken_as_they_are(monkeypatch):
    monkeypatch.setattr(precision, "native_bf16", lambda device=None: False)
    assert resolve_bf16(True) is True and resolve_bf16(False) is False and resolve_bf16(NATIVE) is False
    with pytest.raises(ValueError, match=r"bf16: expected true, false or 'native', got 'yes'"):
        resolve_bf16("yes")


def test_other_devices_are_not_native():
    assert native_bf16("meta") is False
