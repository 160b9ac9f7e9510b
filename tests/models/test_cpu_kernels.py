"""The C kernels of the Mamba-1 and Mamba-2 scans against the float64 oracles; the PyTorch paths
where they are off."""

from pathlib import Path

import pytest
import torch

from aloha_gpa.models import cpu_kernels
from aloha_gpa.models.mamba import Mamba, selective_scan_channels_last, selective_scan_reference
from aloha_gpa.models.mamba2 import Mamba2, RMSNormGated, ssd_chunked, ssd_reference

from .test_mamba import channels_last, scan_inputs
from .test_mamba2 import ssd_inputs

torch.set_num_threads(1)

needs_kernel = pytest.mark.skipif(not cpu_kernels.available(), reason="no C compiler here")


def float32_inputs(length, seed=0, **shape):
    """ssd_inputs in float32 without gradients or an initial state, and a skip D."""
    inputs = {k: v.detach().float() for k, v in ssd_inputs(length, seed=seed, **shape).items()}
    inputs["initial_state"] = None
    inputs["D"] = torch.randn(inputs["x"].shape[2], generator=torch.Generator().manual_seed(seed))
    return inputs


def flipped(tensor):
    return None if tensor is None or tensor.dim() < 3 else tensor.flip(1)


def reference(inputs, reverse):
    """The oracle's y and state; for ``reverse`` on the flipped sequence, y flipped back."""
    if not reverse:
        return ssd_reference(**inputs, chunk=8)
    sequence = {k: flipped(v) if k in ("x", "dt", "B", "C") else v for k, v in inputs.items()}
    y, state = ssd_reference(**sequence, chunk=8)
    return y.flip(1), state


def count_calls(monkeypatch, name):
    """A list that grows by one on every call of ``cpu_kernels.<name>`` (which still runs)."""
    calls, kernel = [], getattr(cpu_kernels, name)
    monkeypatch.setattr(cpu_kernels, name, lambda *a, **k: calls.append(1) or kernel(*a, **k))
    return calls


def assert_the_kernel_path_matches_pytorch(mixer, tokens, kernel, monkeypatch):
    """Inference through ``cpu_kernels.<kernel>`` equals the PyTorch path (1e-5), is the same with
    its ranges over three threads, and training (autograd) never calls it. (The same up to float
    rounding, not bit for bit: PyTorch's own matmuls around the kernels block by thread count on
    some CPUs, an AVX2 EPYC here; the kernels' splits are bit-equal, tested on the kernels.)"""
    calls = count_calls(monkeypatch, kernel)
    threads = torch.get_num_threads()
    with torch.no_grad():
        with_kernel = mixer(tokens)
        torch.set_num_threads(3)  # the heads or channels split over three threads
        try:
            split = mixer(tokens)
        finally:
            torch.set_num_threads(threads)
        monkeypatch.setattr(cpu_kernels, "available", lambda: False)
        without = mixer(tokens)
    assert calls == [1, 1]
    torch.testing.assert_close(with_kernel, without, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(split, with_kernel, atol=1e-7, rtol=1e-6)
    mixer(tokens).sum().backward()  # training: autograd through PyTorch, never the kernel
    assert calls == [1, 1] and mixer.in_proj.weight.grad is not None


def assert_relative(actual, expected, tolerance=1e-4):
    error = (actual.double() - expected).abs().max() / expected.abs().max()
    assert error <= tolerance, f"relative error {error:.2e}"


SHAPES = {
    "token by token": {"heads": 6, "headdim": 16, "state": 8, "groups": 3},
    "register blocks": {"heads": 4, "headdim": 32, "state": 32, "groups": 2},
}
"""Heads the kernel runs token by token (any size), and in register blocks (16 channels x 16 state
entries, where both divide by 16)."""


@needs_kernel
@pytest.mark.parametrize("length", [1, 31, 302])
@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("shape", SHAPES)
def test_the_kernel_equals_the_reference(length, reverse, shape, monkeypatch):
    calls = count_calls(monkeypatch, "ssd_scan")
    inputs = float32_inputs(length, **SHAPES[shape])
    y, state = ssd_chunked(**inputs, chunk=8, reverse=reverse)
    assert calls == [1] and y.dtype == torch.float32 and y.is_contiguous()
    expected_y, expected_state = reference(inputs, reverse)
    assert_relative(y, expected_y)
    assert_relative(state, expected_state)


@needs_kernel
@pytest.mark.parametrize("shape", [{"headdim": 8, "state": 4}, {"headdim": 16, "state": 16}])
def test_strided_slices_of_one_tensor_and_two_threads_give_the_same_result(shape):
    inputs = float32_inputs(40, heads=4, groups=2, **shape)
    x, B, C = inputs["x"], inputs["B"], inputs["C"]
    packed = torch.cat([x.flatten(2), B.flatten(2), C.flatten(2)], dim=-1)  # as the conv output
    views = torch.split(packed, [x[0, 0].numel(), B[0, 0].numel(), C[0, 0].numel()], dim=-1)
    x_view, B_view, C_view = (v.unflatten(-1, t.shape[2:]) for v, t in zip(views, (x, B, C), strict=True))
    assert not x_view.is_contiguous()
    single = cpu_kernels.ssd_scan(x, inputs["dt"], inputs["A"], B, C, inputs["D"], False)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        split = cpu_kernels.ssd_scan(x_view, inputs["dt"], inputs["A"], B_view, C_view, inputs["D"], False)
    finally:
        torch.set_num_threads(threads)
    for a, b in zip(single, split, strict=True):
        torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_gradients_and_float64_take_the_pytorch_path(monkeypatch):
    monkeypatch.setattr(cpu_kernels, "ssd_scan", lambda *a: pytest.fail("the kernel ran"))
    inputs = float32_inputs(9)
    inputs["x"].requires_grad_()
    y, _ = ssd_chunked(**inputs, chunk=4)  # autograd: PyTorch
    assert y.requires_grad
    double = {k: v.detach().double() if v is not None else None for k, v in inputs.items()}
    ssd_chunked(**double, chunk=4)  # float64: PyTorch


@pytest.mark.parametrize("reverse", [False, True])
def test_without_the_kernel_the_pytorch_path_gives_the_same(reverse, monkeypatch):
    monkeypatch.setattr(cpu_kernels, "available", lambda: False)
    inputs = float32_inputs(45, heads=6, headdim=16, state=8, groups=3)
    y, state = ssd_chunked(**inputs, chunk=8, reverse=reverse)
    expected_y, expected_state = reference(inputs, reverse)
    assert_relative(y, expected_y)
    assert_relative(state, expected_state)


@needs_kernel
@pytest.mark.parametrize("bidirectional", [True, False])
@pytest.mark.parametrize(
    ("length", "groups", "headdim", "d_state"),
    [
        (37, 1, 16, 8),  # the scans token by token
        (3, 2, 16, 8),  # shorter than the conv
        (37, 2, 16, 16),  # the scans in register blocks
        (37, 16, 8, 8),  # norm groups of 8 channels: the module's norm
    ],
)
def test_the_mixer_gives_the_same_with_and_without_the_kernel(
    bidirectional, length, groups, headdim, d_state, monkeypatch
):
    torch.manual_seed(0)
    mixer = Mamba2(64, d_state=d_state, headdim=headdim, ngroups=groups, bidirectional=bidirectional).eval()
    assert_the_kernel_path_matches_pytorch(mixer, torch.randn(2, length, 64), "mamba2_scans", monkeypatch)


def test_a_compiler_that_fails_warns_once_and_leaves_pytorch(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "false")  # exists, exits 1
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cpu_kernels._library.cache_clear()
    try:
        with pytest.warns(UserWarning, match="the C scan kernels did not build"):
            assert not cpu_kernels.available()
        assert not cpu_kernels.available()  # cached: no second warning
        monkeypatch.setenv("CC", "cc")
        monkeypatch.setenv("ALOHA_GPA_CPU_KERNELS", "0")
        cpu_kernels._library.cache_clear()
        assert not cpu_kernels.available()
    finally:
        cpu_kernels._library.cache_clear()


def mamba1_inputs(length, reverse):
    """Float32 channels-last inputs without gradients, and the float64 reference's output."""
    inputs = {k: v.detach() for k, v in scan_inputs(length, channels=40, state=16).items()}
    fast, flipped = channels_last(inputs, reverse)
    expected = selective_scan_reference(**flipped)
    fast = {k: v.float() for k, v in fast.items()}
    return fast, (expected.flip(-1) if reverse else expected).mT


@needs_kernel
@pytest.mark.parametrize("length", [1, 31, 302])
@pytest.mark.parametrize("reverse", [False, True])
def test_the_mamba1_kernel_equals_the_reference(length, reverse, monkeypatch):
    calls = count_calls(monkeypatch, "selective_scan")
    fast, expected = mamba1_inputs(length, reverse)
    with torch.no_grad():
        y = selective_scan_channels_last(**fast, reverse=reverse)
    assert calls == [1] and y.dtype == torch.float32
    assert_relative(y, expected)


@needs_kernel
def test_the_mamba1_kernel_splits_channels_over_threads_and_survives_strong_decay():
    fast, _ = mamba1_inputs(50, False)
    fast["delta"] = fast["delta"] * 200  # decays far below float32's smallest normal number
    threads = torch.get_num_threads()
    with torch.no_grad():
        single = selective_scan_channels_last(**fast)
        torch.set_num_threads(3)
        try:
            split = selective_scan_channels_last(**fast)
        finally:
            torch.set_num_threads(threads)
    assert torch.isfinite(single).all()
    torch.testing.assert_close(single, split, atol=0, rtol=0)


@needs_kernel
@pytest.mark.parametrize("bidirectional", [True, False])
@pytest.mark.parametrize(("length", "d_state"), [(37, 16), (3, 4), (1, 16)])  # 3, 1: shorter than the conv
def test_the_mamba1_mixer_gives_the_same_with_and_without_the_kernel(
    bidirectional, length, d_state, monkeypatch
):
    torch.manual_seed(0)
    mixer = Mamba(32, d_state=d_state, bidirectional=bidirectional).eval()
    assert_the_kernel_path_matches_pytorch(mixer, torch.randn(2, length, 32), "mamba1_scans", monkeypatch)


@needs_kernel
@pytest.mark.parametrize("directions", [1, 2])
def test_the_fused_mamba1_scans_equal_the_float64_scan(directions):
    """Softplus across its branches (raw dt from -30 to 30), the D skip, the gate, the direction
    mean, direction 1 from the last token."""
    generator = torch.Generator().manual_seed(0)
    batch, length, channels, state = 2, 29, 32, 16
    u = torch.randn(directions, batch, length, channels, generator=generator)
    delta = torch.empty(directions, batch, length, channels).uniform_(-30, 30, generator=generator)
    delta_bias = torch.randn(directions, channels, generator=generator)
    A = -torch.rand(directions, channels, state, generator=generator) * 4
    bc = torch.randn(directions, batch, length, 3 + 2 * state, generator=generator)  # [dt, B, C]
    D = torch.randn(directions, channels, generator=generator)
    z = torch.randn(batch, length, 2 * channels, generator=generator)[..., channels:]  # a strided slice
    y = cpu_kernels.mamba1_scans(u, delta, delta_bias, A.mT, bc, 3, D, z)
    expected = 0
    for index in range(directions):
        B, C = bc[index, ..., 3 : 3 + state], bc[index, ..., 3 + state :]
        parts = (u[index], delta[index], A[index], B, C, D[index], z, delta_bias[index])
        expected = expected + selective_scan_channels_last(
            *(t.double() for t in parts), True, reverse=index == 1
        )  # float64: the PyTorch scan
    assert_relative(y, expected / directions)


def test_a_mamba1_mixer_the_kernels_do_not_fit_runs_pytorch(monkeypatch):
    monkeypatch.setattr(cpu_kernels, "mamba1_scans", lambda *a, **k: pytest.fail("the kernel ran"))
    mixer = Mamba(32, d_state=32, bidirectional=True).eval()  # more than 16 state entries
    with torch.no_grad():
        assert mixer(torch.randn(1, 9, 32)).shape == (1, 9, 32)


@needs_kernel
def test_the_mamba1_kernels_see_parameter_changes_and_stay_close_under_bf16(monkeypatch):
    torch.manual_seed(0)
    mixer = Mamba(32, d_state=16, bidirectional=True).eval()
    tokens = torch.randn(1, 20, 32)
    with torch.no_grad():
        mixer(tokens)  # packs the kernels' parameters
        for parameter in (mixer.conv1d_b.weight, mixer.A_b_log, mixer.D, mixer.dt_proj_b.bias):
            parameter.mul_(1.5)  # in place, as an optimizer step
        with_kernel = mixer(tokens)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            fast = mixer(tokens)
        monkeypatch.setattr(cpu_kernels, "available", lambda: False)
        without = mixer(tokens)
    torch.testing.assert_close(with_kernel, without, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(fast.float(), without, atol=0.05, rtol=0.05)


@needs_kernel
@pytest.mark.parametrize("gate_dtype", [torch.float32, torch.bfloat16])
@pytest.mark.parametrize("out_dtype", [torch.float32, torch.bfloat16])
def test_the_gated_rms_norm_kernel_equals_the_module(gate_dtype, out_dtype):
    torch.manual_seed(0)
    norm = RMSNormGated(64, group_size=32)
    with torch.no_grad():
        norm.weight.uniform_(0.5, 1.5)
    y = torch.randn(2, 9, 64)
    z = torch.randn(2, 9, 100).to(gate_dtype)[..., 10:74]  # a strided slice, as in_proj's z
    expected = norm(y, z).to(out_dtype)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        got = cpu_kernels.gated_rms_norm(y, z, norm.weight, norm.eps, norm.group_size, out_dtype)
    finally:
        torch.set_num_threads(threads)
    assert got.dtype == out_dtype
    tolerance = 1e-5 if out_dtype == torch.float32 else 2**-8  # at most one bf16 rounding step
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=tolerance)


@needs_kernel
def test_the_gated_rms_norm_kernel_refuses_groups_it_cannot_vectorise():
    with pytest.raises(ValueError, match="multiple of 16 channels"):
        cpu_kernels.gated_rms_norm(torch.randn(1, 3, 48), torch.randn(1, 3, 48), torch.ones(48), 1e-5, 24)


@needs_kernel
def test_the_mixer_under_bf16_autocast_stays_close_to_float32():
    torch.manual_seed(0)
    mixer = Mamba2(64, d_state=16, headdim=16, bidirectional=True).eval()
    tokens = torch.randn(1, 50, 64)
    with torch.no_grad():
        exact = mixer(tokens)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            fast = mixer(tokens)
    assert fast.dtype == torch.bfloat16
    torch.testing.assert_close(fast.float(), exact, atol=0.05, rtol=0.05)


@needs_kernel
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux's /proc")
def test_the_kernels_share_the_openmp_runtime_torch_loaded():
    """Where PyTorch's OpenMP runtime has the plain soname (libgomp.so.1, as in its PyPI wheels
    here), the kernels' library binds to it instead of loading a second one."""
    assert cpu_kernels.available()
    mapped = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines() if "/" in line}
    openmp = {path for path in mapped if Path(path).name.startswith(("libgomp", "libiomp"))}
    torch_lib = Path(torch.__file__).resolve().parent
    torchs = {path for path in openmp if Path(path).resolve().is_relative_to(torch_lib)}
    if {Path(path).name for path in torchs} != {"libgomp.so.1"}:
        pytest.skip(f"PyTorch's OpenMP runtime here is not a plain libgomp.so.1: {sorted(openmp)}")
    assert openmp == torchs, f"a second OpenMP runtime is loaded: {sorted(openmp - torchs)}"


def test_a_float64_mixer_keeps_float64_and_the_pytorch_scans(monkeypatch):
    monkeypatch.setattr(cpu_kernels, "mamba2_scans", lambda *a, **k: pytest.fail("the kernel ran"))
    mixer = Mamba2(64, d_state=16, headdim=16, bidirectional=True).double().eval()
    with torch.no_grad():
        assert mixer(torch.randn(1, 20, 64, dtype=torch.float64)).dtype == torch.float64


@needs_kernel
def test_the_kernel_sees_parameter_changes(monkeypatch):
    torch.manual_seed(0)
    mixer = Mamba2(64, d_state=16, headdim=16, bidirectional=True).eval()
    tokens = torch.randn(1, 20, 64)
    with torch.no_grad():
        mixer(tokens)  # packs the kernel's parameters
        for parameter in (mixer.conv1d_b.weight, mixer.A_b_log, mixer.D, mixer.dt_bias_b):
            parameter.mul_(1.5)  # in place, as an optimizer step
        with_kernel = mixer(tokens)
        monkeypatch.setattr(cpu_kernels, "available", lambda: False)
        without = mixer(tokens)
    torch.testing.assert_close(with_kernel, without, atol=1e-5, rtol=1e-4)
