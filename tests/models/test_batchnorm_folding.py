"""The ResNet trunk infers through a BatchNorm-folded copy: same outputs, refreshed, never trained."""

import pytest
import torch

from aloha_gpa.models.backbones import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ImageNormalize,
    ImageTokenizer,
    ResNetTrunk,
)
from aloha_gpa.models.batchnorm_folding import BATCHNORMS, folded
from aloha_gpa.models.bf16_weights import _cached_parameters

torch.set_num_threads(1)


def trunk_with_statistics(frozen: bool) -> ResNetTrunk:
    """A trunk whose BatchNorms have non-trivial statistics and affine terms (eval mode)."""
    torch.manual_seed(0)
    trunk = ResNetTrunk(frozen_batchnorm=frozen)
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for name, tensor in trunk.named_buffers():
            if name.endswith(("running_mean", "weight", "bias")):
                tensor.copy_(0.2 * torch.randn(tensor.shape, generator=generator) + name.endswith("weight"))
            elif name.endswith("running_var"):
                tensor.copy_(torch.rand(tensor.shape, generator=generator) + 0.5)
        for name, parameter in trunk.named_parameters():
            if "bn" in name or "downsample.1" in name:
                parameter.copy_(
                    0.2 * torch.randn(parameter.shape, generator=generator) + name.endswith("weight")
                )
    return trunk.eval()


def images(batch: int = 2) -> torch.Tensor:
    return torch.rand(batch, 3, 64, 96, generator=torch.Generator().manual_seed(2))


@pytest.mark.parametrize("frozen", [True, False])
def test_the_folded_copy_gives_the_trunk_s_outputs(frozen):
    trunk, x = trunk_with_statistics(frozen), images()
    reference = trunk.body(x)  # autograd on: the network itself
    with torch.no_grad():
        fast = trunk(x)
    torch.testing.assert_close(fast, reference, rtol=1e-4, atol=1e-4)
    copy = trunk._inference_body.get()
    assert not any(isinstance(m, BATCHNORMS) for m in copy.modules())
    assert all(not p.requires_grad for p in copy.parameters())


def test_bf16_inference_stays_close_to_fp32():
    trunk, x = trunk_with_statistics(True), images()
    with torch.no_grad():
        fp32 = trunk(x)
        with torch.autocast("cpu", torch.bfloat16):
            bf16 = trunk(x)
    assert bf16.dtype == torch.bfloat16
    assert all(p.dtype == torch.bfloat16 for p in trunk._inference_body.get(torch.bfloat16).parameters())
    relative = (bf16.float() - fp32).norm() / fp32.norm()
    assert relative < 0.03, relative


def test_the_copy_follows_changed_weights_and_is_not_saved():
    trunk, x = trunk_with_statistics(False), images()
    with torch.no_grad():
        before = trunk(x)
        copy = trunk._inference_body.get()
        assert trunk._inference_body.get() is copy  # unchanged weights: the same copy
        trunk.body[0].weight.mul_(0.5)  # as an optimizer step would, in place
        after = trunk(x)
        assert trunk._inference_body.get() is not copy
    torch.testing.assert_close(after, trunk.body(x).detach(), rtol=1e-4, atol=1e-4)
    assert not torch.allclose(before, after)
    assert set(trunk.state_dict()) == set(ResNetTrunk().state_dict())  # nothing extra saved
    trunk.load_state_dict(ResNetTrunk().state_dict())
    with torch.no_grad():
        torch.testing.assert_close(trunk(x), trunk.body(x), rtol=1e-4, atol=1e-4)


def test_training_runs_the_network_itself():
    trunk, x = trunk_with_statistics(False), images()
    trunk.train()
    out = trunk(x)
    out.mean().backward()
    assert trunk.body[0].weight.grad is not None
    assert trunk._inference_body._copy is None  # never built for training
    with torch.no_grad():  # train mode without grad (batch statistics): still the network
        trunk(x)
    assert trunk._inference_body._copy is None


def test_bf16_weight_cache_leaves_the_trunk_to_its_copy():
    tokenizer = ImageTokenizer(32)
    cached = [module for module, _ in _cached_parameters(tokenizer)]
    assert cached == [tokenizer.project]


def test_folded_keeps_the_original_untouched():
    trunk = trunk_with_statistics(True)
    state = {k: v.clone() for k, v in trunk.state_dict().items()}
    copy = folded(trunk.body, torch.bfloat16)
    assert all(p.dtype == torch.bfloat16 for p in copy.parameters())
    assert all(torch.equal(v, trunk.state_dict()[k]) for k, v in state.items())


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
def test_image_normalize_is_the_imagenet_formula(dtype):
    raw = torch.randint(0, 256, (2, 3, 8, 8), dtype=torch.uint8)
    x = raw if dtype == torch.uint8 else raw.float() / 255.0
    mean, std = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    expected = (raw.float() / 255.0 - mean) / std
    torch.testing.assert_close(ImageNormalize()(x), expected, rtol=1e-6, atol=1e-6)
