"""bf16 copies of a network's matmul weights, swapped in for inference under bf16 autocast.

Under autocast every ``Linear``, ``Conv2d`` and attention projection casts its fp32 weight to
bf16 on every call: for paper-size ACT that is ~40 M floats read and written per chunk, a quarter
of its bf16 latency on a 2-core CPU. The cast is round-to-nearest, the same as ``.to(bfloat16)``,
so keeping the cast weights and swapping them in gives bit-identical outputs without the per-call
work. Only weights are cached (biases are small, and some are read outside their module, such
as Mamba's ``dt_proj.bias``); convolutions used elementwise (Mamba's depthwise ``Conv1d``) are
left alone. The cache notices any change of the fp32 weights (an optimizer step, a loaded state
dict, a move to another device) through their version counters and storage, and is rebuilt then.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager

import torch
from torch import nn

CACHED = {nn.Linear: ("weight",), nn.Conv2d: ("weight",), nn.MultiheadAttention: ("in_proj_weight",)}
"""The module types whose named parameters autocast casts to bf16 in their forward."""


def _cached_parameters(network: nn.Module) -> list[tuple[nn.Module, str]]:
    """The (module, parameter name) slots to cache; a module with ``own_inference_weights`` set
    (e.g. the ResNet trunk, which infers through its own folded copy) is skipped with its children."""
    found, pending = [], [network]
    while pending:
        module = pending.pop()
        if module is not network and getattr(module, "own_inference_weights", False):
            continue
        for kind, names in CACHED.items():
            if isinstance(module, kind):
                found += [(module, name) for name in names if getattr(module, name, None) is not None]
        pending.extend(reversed(list(module.children())))
    return found


def tensor_stamp(tensors: Iterable[torch.Tensor]) -> list[tuple[int, int, torch.device]]:
    """What tells a cache its tensors changed: storage, in-place version counter and device of
    each (an optimizer step, a loaded state dict or a move all change one of them)."""
    return [(t.data_ptr(), t._version, t.device) for t in tensors]


def network_stamp(network: nn.Module) -> list[tuple[int, int, torch.device]]:
    """The :func:`tensor_stamp` of every parameter and buffer of ``network``."""
    return tensor_stamp([*network.parameters(), *network.buffers()])


class Bf16Weights:
    """The bf16 weight cache of one network (see the module docstring)."""

    def __init__(self, network: nn.Module) -> None:
        self.network = network
        self._copies: list[nn.Parameter] = []
        self._stamp: list[tuple[int, int, torch.device]] = []

    @contextmanager
    def autocast(self, device_type: str, enabled: bool) -> Iterator[None]:
        """bf16 autocast on ``device_type`` when ``enabled``; with autograd off (inference) the
        cached weights are swapped in for the block. Outside autocast regions the modules keep
        their fp32 weights, and training (autograd on) never sees the copies."""
        with torch.autocast(device_type=device_type, dtype=torch.bfloat16, enabled=enabled):
            if enabled and not torch.is_grad_enabled():
                with self.swapped_in():
                    yield
            else:
                yield

    @contextmanager
    def swapped_in(self) -> Iterator[None]:
        """Within the block, the cached modules hold bf16 weights (no gradients flow to them)."""
        slots = _cached_parameters(self.network)
        stamp = tensor_stamp(module._parameters[name] for module, name in slots)
        if stamp != self._stamp:  # also differs when the set of cached parameters changed
            self._copies = [
                nn.Parameter(module._parameters[name].detach().to(torch.bfloat16), requires_grad=False)
                for module, name in slots
            ]
            self._stamp = stamp
        originals = [module._parameters[name] for module, name in slots]
        try:
            for (module, name), copy in zip(slots, self._copies, strict=True):
                module._parameters[name] = copy
            yield
        finally:
            for (module, name), original in zip(slots, originals, strict=True):
                module._parameters[name] = original
