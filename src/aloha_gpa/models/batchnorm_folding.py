"""Inference copies of a ResNet with every eval-mode BatchNorm folded into its convolution.

At inference a BatchNorm after a convolution is a fixed per-channel affine map, so it can be
multiplied into the convolution's weight and bias (``torch.nn.utils.fusion.fuse_conv_bn_eval``).
For paper-size ACT on a 2-core CPU the 20 BatchNorm passes over the trunk's feature maps were
~8% of a bf16 chunk. :class:`FoldedCopy` keeps one folded copy of a network (fp32, or bf16 for
bf16 autocast: cast once instead of on every call) and builds it anew whenever a parameter or
buffer of the original changes (an optimizer step, a loaded state dict, a move to another
device), through their version counters and storage. The copy is not a submodule, so it is
never saved, trained or moved; outputs equal the unfolded network's up to float rounding.

The pairs are found by registration order, a ``Conv2d`` followed by a BatchNorm among the same
parent's children, which is how torchvision's ResNets register them (``conv1``/``bn1``,
``downsample.0``/``downsample.1``); only use it on networks built that way.
"""

from __future__ import annotations

import copy
import itertools

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights
from torchvision.ops.misc import FrozenBatchNorm2d

from aloha_gpa.models.bf16_weights import network_stamp

BATCHNORMS = (nn.BatchNorm2d, FrozenBatchNorm2d)


def _fold_children(parent: nn.Module) -> None:
    """Fold each (Conv2d, BatchNorm) pair of ``parent``'s children in place; recurse."""
    children = list(parent.named_children())
    for (_, conv), (norm_name, norm) in itertools.pairwise(children):
        if isinstance(conv, nn.Conv2d) and isinstance(norm, BATCHNORMS):
            weight, bias = fuse_conv_bn_weights(
                conv.weight, conv.bias, norm.running_mean, norm.running_var, norm.eps, norm.weight, norm.bias
            )
            conv.weight, conv.bias = weight, bias
            setattr(parent, norm_name, nn.Identity())
    for child in parent.children():
        _fold_children(child)


def folded(network: nn.Module, dtype: torch.dtype = torch.float32) -> nn.Module:
    """An eval-mode copy of ``network`` with its BatchNorms folded, in ``dtype``, without grads."""
    copied = copy.deepcopy(network).eval()
    with torch.no_grad():
        _fold_children(copied)
    copied.to(dtype)
    for parameter in copied.parameters():
        parameter.requires_grad_(False)
    return copied


class FoldedCopy:
    """The folded inference copy of one network, rebuilt when the network changes."""

    def __init__(self, network: nn.Module) -> None:
        self.network = network
        self._copy: nn.Module | None = None
        self._stamp: tuple = ()

    def get(self, dtype: torch.dtype = torch.float32) -> nn.Module:
        """The copy in ``dtype`` (made or remade when the network's tensors changed)."""
        stamp = (dtype, network_stamp(self.network))
        if self._copy is None or stamp != self._stamp:
            self._copy, self._stamp = folded(self.network, dtype), stamp
        return self._copy
