"""The selective scan against its float64 oracle, and the Mamba mixer's contracts."""

import importlib.util
import math

import pytest
import torch

from aloha_gpa.models.mamba import (
    Mamba,
    _cuda_selective_scan,
    depthwise_conv,
    selective_scan,
    selective_scan_channels_last,
    selective_scan_reference,
)

torch.set_num_threads(1)


def scan_inputs(length, batch=2, channels=5, state=4, dtype=torch.float64, seed=0):
    generator = torch.Generator().manual_seed(seed)

    def randn(*shape):
        return torch.randn(*shape, generator=generator, dtype=dtype).requires_grad_()

    A = (-torch.rand(channels, state, generator=generator, dtype=dtype) - 0.1).requires_grad_()
    return {
        "u": randn(batch, channels, length),
        "delta": randn(batch, channels, length),
        "A": A,
        "B": randn(batch, state, length),
        "C": randn(batch, state, length),
        "D": randn(channels),
        "z": randn(batch, channels, length),
        "delta_bias": randn(channels),
    }


OPTIONALS = [(), ("z",), ("D",), ("delta_bias",), ("z", "D", "delta_bias")]


@pytest.mark.parametrize("length", [1, 31, 33, 257])
@pytest.mark.parametrize("optional", OPTIONALS)
def test_scan_outputs_and_gradients_match_the_float64_reference(length, optional):
    inputs = scan_inputs(length)
    for name in ("z", "D", "delta_bias"):
        if name not in optional:
            inputs[name] = None
    tensors = {k: v for k, v in inputs.items() if v is not None}
    reference = selective_scan_reference(**inputs)
    fast_inputs = {k: v.detach().float().requires_grad_() for k, v in tensors.items()}
    fast = selective_scan(**{**inputs, **fast_inputs}, block=8)
    assert fast.dtype == torch.float32 and fast.shape == (2, 5, length)
    torch.testing.assert_close(fast.double(), reference, atol=1e-5, rtol=1e-5)
    upstream = torch.randn_like(reference)
    expected = torch.autograd.grad(reference, list(tensors.values()), upstream)
    got = torch.autograd.grad(fast, list(fast_inputs.values()), upstream.float())
    for name, a, b in zip(tensors, got, expected, strict=True):
        torch.testing.assert_close(a.double(), b, atol=1e-4, rtol=1e-4, msg=name)


def channels_last(inputs, reverse):
    """The inputs of ``selective_scan_channels_last`` and what the reference must see."""
    sequences = ("u", "delta", "B", "C", "z")
    fast = {k: (v.mT if k in sequences else v) for k, v in inputs.items()}
    flipped = {k: (v.flip(-1) if k in sequences and reverse else v) for k, v in inputs.items()}
    return fast, flipped


@pytest.mark.parametrize("length", [1, 31, 257])
@pytest.mark.parametrize("reverse", [False, True])
def test_channels_last_scan_forwards_and_backwards_matches_the_reference(length, reverse):
    """The mixer's path: (b, L, d) tensors, reverse = scanning the flipped sequence."""
    inputs = scan_inputs(length)
    _, reference_inputs = channels_last(inputs, reverse)
    reference = selective_scan_reference(**reference_inputs)
    reference = reference.flip(-1) if reverse else reference
    float_inputs = {k: v.detach().float().requires_grad_() for k, v in inputs.items()}
    fast = selective_scan_channels_last(**channels_last(float_inputs, reverse)[0], reverse=reverse, block=8)
    assert fast.shape == (2, length, 5)
    torch.testing.assert_close(fast.mT.double(), reference, atol=1e-5, rtol=1e-5)
    upstream = torch.randn_like(reference)
    expected = torch.autograd.grad(reference, list(inputs.values()), upstream)
    got = torch.autograd.grad(fast.mT, list(float_inputs.values()), upstream.float())
    for name, a, b in zip(inputs, got, expected, strict=True):
        torch.testing.assert_close(a.double(), b, atol=1e-4, rtol=1e-4, msg=name)


@pytest.mark.parametrize("reverse", [False, True])
def test_channels_last_gradcheck_in_float64(reverse):
    inputs = scan_inputs(11, batch=2, channels=3, state=2)
    names = list(inputs)

    def function(*tensors):
        fast, _ = channels_last(dict(zip(names, tensors, strict=True)), reverse)
        return selective_scan_channels_last(**fast, reverse=reverse, block=4)

    assert torch.autograd.gradcheck(function, tuple(inputs.values()), eps=1e-6, atol=1e-6)


def test_gradcheck_in_float64():
    inputs = scan_inputs(11, batch=1, channels=3, state=2)
    names = list(inputs)

    def function(*tensors):
        return selective_scan(**dict(zip(names, tensors, strict=True)), block=4)

    assert torch.autograd.gradcheck(function, tuple(inputs.values()), eps=1e-6, atol=1e-6)


@pytest.mark.parametrize("length", [1, 33, 100])
def test_block_size_does_not_change_the_result(length):
    inputs = scan_inputs(length)
    results = []
    for block in (1, 7, 32, 1000):
        output = selective_scan(**inputs, block=block)
        results.append((output, torch.autograd.grad(output.sum(), list(inputs.values()))))
    for output, grads in results[1:]:
        torch.testing.assert_close(output, results[0][0], atol=1e-12, rtol=0)
        for a, b in zip(grads, results[0][1], strict=True):
            torch.testing.assert_close(a, b, atol=1e-11, rtol=0)


def graph_size(tensor):
    seen, stack = set(), [tensor.grad_fn]
    while stack:
        node = stack.pop()
        if node is None or node in seen:
            continue
        seen.add(node)
        stack.extend(next_node for next_node, _ in node.next_functions)
    return len(seen)


def test_backward_graph_does_not_grow_with_length():
    """One autograd node for the whole scan (its backward is a linear reverse recurrence);
    autograd through a per-step loop would add nodes per step and cost O(L^2)."""
    sizes = [graph_size(selective_scan(**scan_inputs(length))) for length in (16, 256)]
    assert sizes[0] == sizes[1]
    reference = graph_size(selective_scan_reference(**scan_inputs(16)))
    assert reference > 16 * 3


def test_bad_shapes_raise():
    inputs = scan_inputs(5)
    inputs["B"] = inputs["B"][:, :, :4]
    with pytest.raises(ValueError, match=r"selective_scan: expected .* got u \(2, 5, 5\).*B \(2, 4, 4\)"):
        selective_scan(**inputs)


def test_bf16_inputs_are_scanned_in_float32():
    inputs = {k: v.detach().to(torch.bfloat16) for k, v in scan_inputs(40, dtype=torch.float32).items()}
    output = selective_scan(**inputs)
    assert output.dtype == torch.bfloat16
    reference = selective_scan_reference(**{k: v.float() for k, v in inputs.items()})
    torch.testing.assert_close(output.float(), reference, atol=2e-2, rtol=2e-2)


def test_mamba_simple_names_and_initialisation():
    torch.manual_seed(0)
    mixer = Mamba(48, d_state=16, d_conv=4, expand=2)
    names = {name: tuple(p.shape) for name, p in mixer.named_parameters()}
    assert names == {
        "A_log": (96, 16),
        "D": (96,),
        "in_proj.weight": (192, 48),
        "conv1d.weight": (96, 1, 4),
        "conv1d.bias": (96,),
        "x_proj.weight": (3 + 32, 96),
        "dt_proj.weight": (96, 3),
        "dt_proj.bias": (96,),
        "out_proj.weight": (48, 96),
    }
    torch.testing.assert_close(mixer.A_log[7], torch.log(torch.arange(1, 17, dtype=torch.float32)))
    assert torch.all(mixer.D == 1)
    dt = torch.nn.functional.softplus(mixer.dt_proj.bias)
    assert dt.min() >= 1e-3 * (1 - 1e-4) and dt.max() <= 0.1 * (1 + 1e-4)
    assert mixer.dt_proj.weight.abs().max() <= 3**-0.5
    assert mixer.dt_rank == math.ceil(48 / 16)


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("length", [1, 2, 9])
def test_depthwise_conv_is_the_causal_conv1d(reverse, length):
    """Mamba's Conv1d(groups=d, padding=w-1)[..., :L] on channels-last input; reverse = on the flip."""
    conv = torch.nn.Conv1d(6, 6, 4, groups=6, padding=3)
    x = torch.randn(2, length, 6)
    flip = (lambda t: t.flip(1)) if reverse else (lambda t: t)
    expected = flip(conv(flip(x).mT)[..., :length].mT)
    torch.testing.assert_close(depthwise_conv(x, conv.weight, conv.bias, reverse=reverse), expected)


def test_bidirectional_mixer_equals_scanning_the_flipped_sequence():
    """The reverse direction (no flips) is the flipped sequence's forward direction, flipped back."""
    torch.manual_seed(0)
    mamba = Mamba(16, d_state=4, bidirectional=True).eval()
    hidden = torch.randn(2, 13, 16)
    x, z = mamba.in_proj(hidden).chunk(2, dim=-1)
    forward = mamba._direction(x, z, "", reverse=False)
    backward = mamba._direction(x.flip(1), z.flip(1), "_b", reverse=False).flip(1)
    expected = mamba.out_proj((forward + backward) / 2)
    torch.testing.assert_close(mamba(hidden), expected, atol=1e-6, rtol=1e-5)


def test_step_equals_forward():
    torch.manual_seed(1)
    mixer = Mamba(32, d_state=8).eval()
    tokens = torch.randn(3, 19, 32)
    with torch.no_grad():
        full = mixer(tokens)
        conv_state, ssm_state = mixer.allocate_inference_cache(3)
        stepped = torch.cat([mixer.step(tokens[:, t : t + 1], conv_state, ssm_state) for t in range(19)], 1)
    torch.testing.assert_close(stepped, full, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="bidirectional"):
        Mamba(32, bidirectional=True).step(tokens[:, :1], conv_state, ssm_state)


def test_unidirectional_is_causal_and_bidirectional_is_not():
    torch.manual_seed(2)
    tokens = torch.randn(1, 24, 16)
    changed = tokens.clone()
    changed[:, 12] += 1.0
    for bidirectional in (False, True):
        mixer = Mamba(16, bidirectional=bidirectional)
        with torch.no_grad():
            before, after = mixer(tokens), mixer(changed)
        earlier_moved = (before[:, :12] - after[:, :12]).abs().max()
        assert (earlier_moved > 1e-6) == bidirectional
        assert (before[:, 12:] - after[:, 12:]).abs().max() > 1e-6


def test_every_parameter_gets_a_gradient():
    mixer = Mamba(16, bidirectional=True)
    mixer(torch.randn(2, 10, 16)).square().mean().backward()
    missing = [n for n, p in mixer.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert missing == []


@pytest.mark.skipif(importlib.util.find_spec("mamba_ssm") is not None, reason="mamba_ssm is installed")
def test_without_mamba_ssm_the_fused_path_is_off():
    assert _cuda_selective_scan() is None


def test_bf16_autocast_stays_close_to_fp32():
    torch.manual_seed(3)
    mixer = Mamba(32, bidirectional=True)
    tokens = torch.randn(2, 30, 32)
    with torch.no_grad():
        full = mixer(tokens)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            half = mixer(tokens)
    assert half.dtype == torch.bfloat16  # the projections ran in bf16 (the scan in fp32)
    relative = (half.float() - full).norm() / full.norm()
    assert relative < 2e-2
