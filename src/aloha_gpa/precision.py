"""Whether bf16 autocast pays on this machine, and the presets' ``"native"`` bf16 setting.

bf16 matmuls are fast only where the hardware computes them: a CUDA GPU with bf16 support, or a
CPU with AVX-512 BF16 or AMX (a 2-core Xeon of this kind ran bf16 matmuls ~6x faster than
fp32). Elsewhere PyTorch emulates them: on a 2-core AVX2 EPYC a 1024^3 bf16 matmul took 2.5 s
against 26 ms in fp32, and a keyframe training step 15x longer. So the presets ask for bf16
``"native"``: on where it is native, fp32 where it is not; an explicit ``True`` / ``False``
(``--bf16`` / ``--no-bf16``) is taken as it is.
"""

from __future__ import annotations

import torch

NATIVE = "native"
"""A bf16 setting meaning: bf16 where this machine computes it natively (:func:`native_bf16`)."""


def native_bf16(device: torch.device | str | None = None) -> bool:
    """Whether ``device`` (default: CUDA when available, else the CPU) computes bf16 matmuls in
    hardware, so that autocast to bf16 makes them faster rather than slower."""
    device = torch.device(device if device is not None else "cuda" if torch.cuda.is_available() else "cpu")
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    capabilities = torch.cpu.get_capabilities() if hasattr(torch.cpu, "get_capabilities") else {}
    return bool(capabilities.get("avx512_bf16") or capabilities.get("amx_bf16"))


def resolve_bf16(value: bool | str, device: torch.device | str | None = None) -> bool:
    """A bf16 setting as a bool: ``"native"`` becomes :func:`native_bf16` of ``device``."""
    if value == NATIVE:
        return native_bf16(device)
    if isinstance(value, bool):
        return value
    raise ValueError(f"bf16: expected true, false or {NATIVE!r}, got {value!r}")
