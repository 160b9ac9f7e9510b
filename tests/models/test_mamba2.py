"""The chunked SSD scan against its sequential float64 oracle, and the Mamba2 mixer's contracts."""

import importlib.util

import pytest
import torch

from aloha_gpa.models import Normalizer
from aloha_gpa.models.chunk.act import ACT, act_loss
from aloha_gpa.models.chunk.factory import PolicyConfig, build_policy
from aloha_gpa.models.mamba import Mamba
from aloha_gpa.models.mamba2 import Mamba2, _cuda_chunk_scan, ssd_chunked, ssd_reference
from aloha_gpa.models.ram import RAMEncoder

from .test_act import batch, tiny_config

torch.set_num_threads(1)


def ssd_inputs(length, batch=2, heads=4, headdim=3, state=5, groups=2, dtype=torch.float64, seed=0):
    """x, dt, A, B, C and an initial state, all requiring grad (dt > 0, A < 0)."""
    generator = torch.Generator().manual_seed(seed)

    def randn(*shape):
        return torch.randn(*shape, generator=generator, dtype=dtype)

    tensors = {
        "x": randn(batch, length, heads, headdim),
        "dt": torch.rand(batch, length, heads, generator=generator, dtype=dtype) + 0.05,
        "A": -torch.rand(heads, generator=generator, dtype=dtype) * 2 - 0.1,
        "B": randn(batch, length, groups, state),
        "C": randn(batch, length, groups, state),
        "initial_state": randn(batch, heads, headdim, state),
    }
    return {name: t.requires_grad_() for name, t in tensors.items()}


@pytest.mark.parametrize("length", [1, 31, 33, 257])
@pytest.mark.parametrize("chunk", [1, 8, 64])
@pytest.mark.parametrize("with_state", [False, True])
def test_chunked_equals_the_reference(length, chunk, with_state):
    inputs = ssd_inputs(length)
    if not with_state:
        inputs["initial_state"] = None
    y, state = ssd_chunked(**inputs, chunk=chunk)
    expected_y, expected_state = ssd_reference(**inputs, chunk=chunk)
    assert y.shape == (2, length, 4, 3) and state.shape == (2, 4, 3, 5) and y.dtype == torch.float64
    torch.testing.assert_close(y, expected_y, atol=1e-10, rtol=1e-10)
    torch.testing.assert_close(state, expected_state, atol=1e-10, rtol=1e-10)


@pytest.mark.parametrize("chunk", [1, 4, 16])
def test_gradients_equal_the_references(chunk):
    inputs = ssd_inputs(13, seed=1)
    tensors = list(inputs.values())
    generator = torch.Generator().manual_seed(2)
    upstream_y = torch.randn(2, 13, 4, 3, generator=generator, dtype=torch.float64)
    upstream_state = torch.randn(2, 4, 3, 5, generator=generator, dtype=torch.float64)

    def gradients(function):
        y, state = function(**inputs, chunk=chunk)
        return torch.autograd.grad((y * upstream_y).sum() + (state * upstream_state).sum(), tensors)

    for name, got, expected in zip(inputs, gradients(ssd_chunked), gradients(ssd_reference), strict=True):
        torch.testing.assert_close(got, expected, atol=1e-10, rtol=1e-10, msg=name)


def test_gradcheck_in_float64():
    inputs = ssd_inputs(7, batch=1, heads=2, headdim=2, state=2, groups=1, seed=3)
    names = list(inputs)

    def function(*tensors):
        return ssd_chunked(**dict(zip(names, tensors, strict=True)), chunk=3)

    assert torch.autograd.gradcheck(function, tuple(inputs.values()), eps=1e-6, atol=1e-6)


@pytest.mark.parametrize("length", [1, 31, 64])
def test_the_inference_path_equals_the_reference(length):
    """Without autograd the scan writes in place (out=); it must give the same numbers."""
    inputs = ssd_inputs(length, seed=7)
    D = torch.randn(4, dtype=torch.float64)
    expected_y, expected_state = ssd_reference(**inputs, chunk=8, D=D)
    with torch.inference_mode():
        for skip in (D, None):
            y, state = ssd_chunked(**inputs, chunk=8, D=skip)
            wanted = expected_y if skip is not None else expected_y - inputs["x"] * D[:, None]
            assert y.is_contiguous()
            torch.testing.assert_close(y, wanted, atol=1e-10, rtol=1e-10)
            torch.testing.assert_close(state, expected_state, atol=1e-10, rtol=1e-10)


def test_only_the_initial_state_needing_a_gradient_still_gets_one():
    inputs = {k: v.detach() for k, v in ssd_inputs(9, seed=8).items()}
    inputs["initial_state"].requires_grad_()
    y, _ = ssd_chunked(**inputs, chunk=4)
    expected, _ = ssd_reference(**inputs, chunk=4)
    (got,) = torch.autograd.grad(y.sum(), [inputs["initial_state"]])
    (wanted,) = torch.autograd.grad(expected.sum(), [inputs["initial_state"]])
    torch.testing.assert_close(got, wanted, atol=1e-10, rtol=1e-10)


@pytest.mark.parametrize("length", [5, 64])
def test_the_skip_d_is_added_as_in_the_reference(length):
    inputs = ssd_inputs(length, seed=6)
    D = torch.randn(4, dtype=torch.float64, requires_grad=True)
    y, _ = ssd_chunked(**inputs, chunk=8, D=D)
    expected, _ = ssd_reference(**inputs, chunk=8, D=D)
    torch.testing.assert_close(y, expected, atol=1e-10, rtol=1e-10)
    without, _ = ssd_reference(**inputs, chunk=8)
    torch.testing.assert_close(expected - without, inputs["x"] * D[:, None])
    got = torch.autograd.grad(y.sum(), [D, inputs["x"]])
    wanted = torch.autograd.grad(expected.sum(), [D, inputs["x"]])
    for a, b in zip(got, wanted, strict=True):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-10)


def test_chunk_size_does_not_change_the_result():
    inputs = ssd_inputs(100, seed=4)
    results = []
    for chunk in (1, 7, 32, 128):
        y, state = ssd_chunked(**inputs, chunk=chunk)
        results.append((y, state, torch.autograd.grad(y.sum() + state.sum(), list(inputs.values()))))
    for y, state, grads in results[1:]:
        torch.testing.assert_close(y, results[0][0], atol=1e-11, rtol=0)
        torch.testing.assert_close(state, results[0][1], atol=1e-11, rtol=0)
        for a, b in zip(grads, results[0][2], strict=True):
            torch.testing.assert_close(a, b, atol=1e-10, rtol=0)


def test_strong_decay_over_a_long_sequence_stays_finite():
    """The total decay underflows to 0 in float32; the segment sums must not produce nan/inf."""
    inputs = {k: v.detach().float() for k, v in ssd_inputs(300, seed=5).items()}
    inputs["dt"] = inputs["dt"] * 20
    y, state = ssd_chunked(**inputs, chunk=64)
    expected_y, expected_state = ssd_reference(**inputs, chunk=64)
    assert y.dtype == torch.float32 and torch.isfinite(y).all()
    torch.testing.assert_close(y.double(), expected_y, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(state.double(), expected_state, atol=1e-4, rtol=1e-4)


def test_bad_shapes_raise():
    inputs = ssd_inputs(5, heads=4, groups=3)
    with pytest.raises(ValueError, match=r"ssd: expected .* got x \(2, 5, 4, 3\).*B \(2, 5, 3, 5\)"):
        ssd_chunked(**inputs, chunk=4)
    with pytest.raises(ValueError, match="chunk must be >= 1, got 0"):
        ssd_chunked(**ssd_inputs(5), chunk=0)


def test_mamba2_names_and_initialisation():
    torch.manual_seed(0)
    mixer = Mamba2(64, d_state=16, headdim=32, ngroups=2)  # d_inner 128 -> 4 heads
    names = {name: tuple(p.shape) for name, p in mixer.named_parameters()}
    conv_dim = 128 + 2 * 2 * 16
    assert names == {
        "dt_bias": (4,),
        "A_log": (4,),
        "D": (4,),
        "in_proj.weight": (128 + conv_dim + 4, 64),
        "conv1d.weight": (conv_dim, 1, 4),
        "conv1d.bias": (conv_dim,),
        "norm.weight": (128,),
        "out_proj.weight": (64, 128),
    }
    A = torch.exp(mixer.A_log)
    assert A.min() >= 1 and A.max() <= 16 and torch.all(mixer.D == 1)
    dt = torch.nn.functional.softplus(mixer.dt_bias)
    assert dt.min() >= 1e-3 * (1 - 1e-4) and dt.max() <= 0.1 * (1 + 1e-4)
    reverse = {name for name, _ in Mamba2(64, headdim=32, bidirectional=True).named_parameters()}
    assert {"conv1d_b.weight", "conv1d_b.bias", "dt_bias_b", "A_b_log", "D_b"} <= reverse
    with pytest.raises(ValueError, match="d_inner = expand \\* d_model = 96 must divide by headdim=64"):
        Mamba2(48)


def test_step_equals_forward():
    torch.manual_seed(1)
    mixer = Mamba2(32, d_state=8, headdim=16, ngroups=2, chunk_size=8).eval()
    tokens = torch.randn(3, 19, 32)
    with torch.no_grad():
        full = mixer(tokens)
        conv_state, ssm_state = mixer.allocate_inference_cache(3)
        stepped = torch.cat([mixer.step(tokens[:, t : t + 1], conv_state, ssm_state) for t in range(19)], 1)
    torch.testing.assert_close(stepped, full, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="bidirectional"):
        Mamba2(32, headdim=16, bidirectional=True).step(tokens[:, :1], conv_state, ssm_state)


def test_unidirectional_is_causal_and_bidirectional_is_not():
    torch.manual_seed(2)
    tokens = torch.randn(1, 24, 32)
    changed = tokens.clone()
    changed[:, 12] += 1.0
    for bidirectional in (False, True):
        mixer = Mamba2(32, d_state=8, headdim=16, chunk_size=8, bidirectional=bidirectional)
        with torch.no_grad():
            before, after = mixer(tokens), mixer(changed)
        earlier_moved = (before[:, :12] - after[:, :12]).abs().max()
        assert (earlier_moved > 1e-6) == bidirectional
        assert (before[:, 12:] - after[:, 12:]).abs().max() > 1e-6


def test_every_parameter_gets_a_gradient():
    mixer = Mamba2(32, d_state=8, headdim=16, chunk_size=4, bidirectional=True)
    mixer(torch.randn(2, 10, 32)).square().mean().backward()
    missing = [n for n, p in mixer.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert missing == []


@pytest.mark.skipif(importlib.util.find_spec("mamba_ssm") is not None, reason="mamba_ssm is installed")
def test_without_mamba_ssm_the_fused_path_is_off():
    assert _cuda_chunk_scan() is None


def test_bf16_autocast_stays_close_to_fp32():
    torch.manual_seed(3)
    mixer = Mamba2(64, d_state=16, headdim=32, chunk_size=16, bidirectional=True)
    tokens = torch.randn(2, 45, 64)
    with torch.no_grad():
        full = mixer(tokens)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            half = mixer(tokens)
    assert half.dtype == torch.bfloat16  # the projections ran in bf16 (the scan in fp32)
    relative = (half.float() - full).norm() / full.norm()
    assert relative < 2e-2


def test_ram_with_mamba2_inside_act_trains_every_parameter():
    config = tiny_config(cameras=("top", "left_wrist"))
    encoder = RAMEncoder(
        config.d_model, n_views=2, n_layers=1, n_heads=4, dim_feedforward=64, d_state=8, mixer="mamba2"
    )
    model = ACT(config, encoder=encoder)
    data = batch(cameras=2, image=(64, 64))
    predicted, posterior = model(data["images"], data["qpos"], data["action"], data["is_pad"])
    assert predicted.shape == (2, 8, 14)
    act_loss(predicted, data["action"], data["is_pad"], posterior, 10.0)[0].backward()
    missing = [name for name, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert missing == []
    assert isinstance(encoder.layers[0].mamba, Mamba2)


def test_unknown_mixer_is_reported():
    with pytest.raises(ValueError, match=r"unknown mixer 'mamba3'; allowed: \['mamba', 'mamba2'\]"):
        RAMEncoder(32, n_views=1, n_layers=1, n_heads=4, dim_feedforward=64, mixer="mamba3")


def test_build_policy_with_the_mamba2_mixer():
    config = PolicyConfig(act=tiny_config(), ram_layers=1, ram_d_state=8, ram_mixer="mamba2")
    policy = build_policy("ram", config, Normalizer.identity(14, 14)).eval()
    assert isinstance(policy.network.encoder.layers[0].mamba, Mamba2)
    data = batch(size=1)
    chunk = policy.predict_action_chunk({"images": data["images"], "qpos": data["qpos"]})
    assert chunk.shape == (1, 8, 14) and torch.isfinite(chunk).all()
    default = build_policy("ram", PolicyConfig(act=tiny_config(), ram_layers=1), Normalizer.identity(14, 14))
    assert isinstance(default.network.encoder.layers[0].mamba, Mamba)
