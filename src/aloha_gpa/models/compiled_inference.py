"""A network's inference forward compiled by ``torch.compile`` with inductor's weight freezing.

Eager PyTorch runs every ReLU, residual add, max-pool and layer norm as its own pass over memory
and converts layouts around oneDNN's kernels. Inductor with ``freezing`` treats the weights as
constants: it folds each BatchNorm into its convolution, casts and pre-packs the weights for
oneDNN once, and fuses the elementwise work into the matmuls and convolutions around it (paper-size
ACT's bf16 chunk ran about 1.5x faster on a 2-core CPU). Frozen weights are baked into the
compiled code, so :class:`CompiledInference` compiles again whenever a weight or buffer of the
network changes (an optimizer step, a loaded state dict, a move: the same stamp the bf16 cache
uses). The selective scans stay eager (``torch.compiler.disable`` on them): inductor unrolls their
per-step loops, which ran slower than the hand-written kernels. Only inference uses it; training
and anything needing gradients runs the network eagerly. Where compilation fails (no C++ compiler,
an unsupported platform) it warns once and runs eagerly.
"""

from __future__ import annotations

import inspect
import warnings
from typing import Any

import torch
import torch._dynamo
import torch._inductor.config
from torch import nn

from aloha_gpa.models.bf16_weights import network_stamp

RECOMPILE_LIMIT = 64
"""Compiled versions kept per function. Frozen weights make every module instance its own entry:
a RAM's mixer code runs once per layer and direction (8 entries at 4 layers), and dynamo's
default limit of 8 would leave the rest eager."""
_OPTIONS = inspect.signature(torch.compile).parameters
_OWN_RECOMPILE_COUNT = {
    **({"recompile_limit": RECOMPILE_LIMIT} if "recompile_limit" in _OPTIONS else {}),
    **({"isolate_recompiles": True} if "isolate_recompiles" in _OPTIONS else {}),
}
"""Where torch offers them: the limit above, counted for each compiled network on its own (so
that several policies in one process do not share one count)."""


class CompiledInference:
    """``network(*args)`` for inference, compiled on first use and after any weight change.

    Not a submodule of its owner (a plain attribute), so nothing of it is saved or moved. The
    first call compiles (tens of seconds on a CPU); later calls with the same input shapes and
    autocast state reuse the compiled code, a new shape or precision compiles once more.
    """

    def __init__(self, network: nn.Module) -> None:
        self.network = network
        self._compiled: Any = None
        self._stamp: list[tuple[int, int, torch.device]] = []
        self.failed: str | None = None  # why compilation failed; then every call runs eagerly

    def __call__(self, *args: torch.Tensor) -> Any:
        if torch.is_grad_enabled():
            raise RuntimeError("CompiledInference: inference only; call it under torch.no_grad()")
        if self.failed is not None:
            return self.network(*args)
        stamp = network_stamp(self.network)
        if self._compiled is None or stamp != self._stamp:
            if self._compiled is not None:
                torch._dynamo.reset()  # frozen constants of the old weights live in the cached code
            self._compiled = torch.compile(self.network, dynamic=False, **_OWN_RECOMPILE_COUNT)
            self._stamp = stamp
        try:
            with torch._inductor.config.patch(freezing=True):
                return self._compiled(*args)
        except torch._dynamo.exc.BackendCompilerFailed as error:  # e.g. no working C++ compiler
            cause = getattr(error, "inner_exception", error)
            self.failed = f"{type(cause).__name__}: {(str(cause).strip().splitlines() or [''])[0]}"
            warnings.warn(f"torch.compile failed, running eagerly ({self.failed})", stacklevel=2)
            return self.network(*args)
