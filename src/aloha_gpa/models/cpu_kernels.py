"""C kernels of the Mamba-1 and Mamba-2 mixers at inference, compiled on first use where a C
compiler is.

Without autograd a scan needs neither blocks of saved states nor chunks: the state is decayed and
driven token by token and read out at once. The Mamba-2 (SSD) kernels keep a (headdim, d_state)
state per head, ``h_t = exp(dt_t A) h_{t-1} + dt_t x_t B_t``, ``y_t = h_t C_t + D x_t``, in
registers for each block of 16 channels x 16 state entries where the sizes divide by 16; the
Mamba-1 kernels a (d_state, 16) state per block of 16 channels with a decay per channel and state
entry, ``h_t = exp(delta_t A) h_{t-1} + delta_t u_t B_t``, ``y_t = C_t h_t``. ``mamba2_scans``
does both directions' convs, SiLU, scans and skips of a ``Mamba2`` call and ``gated_rms_norm`` its
norm; ``mamba1_conv`` and ``mamba1_scans`` do a ``Mamba`` call's convs + SiLU and its softplus,
scans, skips, direction mean and gate, around the x / dt projections. Each is one pass over the
sequence, where the PyTorch paths run tens of small kernels and passes over memory. They read
strided rows (slices of the projections, no copies; float32 or bfloat16 where noted), scan
forwards or backwards (the second direction of a bidirectional mixer, no flips), and split heads,
channels or tokens into ``torch.get_num_threads()`` ranges run by OpenMP: the library links the
``libgomp`` soname, which the dynamic loader resolves to the runtime PyTorch already loaded, so
its threads are PyTorch's, awake between ops (Python threads cost more to wake than a kernel call
at 300 tokens takes). exp, log, SiLU and softplus are vector code (Cephes polynomials). Results
equal the float64 references to ~1e-7 relative (tested).

They are built with the system's C compiler (``$CC`` or ``cc``; ``-O3``, FMA contraction,
``-fopenmp`` where it works, clones for AVX-512, AVX2 and plain x86-64 picked at load time on
x86-64 Linux) into ``$XDG_CACHE_HOME/aloha_gpa`` (default ``~/.cache/aloha_gpa``), once per source,
compiler and flags. Where that fails, or with ``ALOHA_GPA_CPU_KERNELS=0``, :func:`available` is
false and the callers run PyTorch; training (autograd) always runs PyTorch: no gradients are
computed here.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from functools import cache
from importlib import resources
from pathlib import Path

import torch
from einops import rearrange

from aloha_gpa.models.bf16_weights import tensor_stamp

_CLONES = '__attribute__((target_clones("avx512f", "avx2", "default")))'

SOURCE = resources.files(__package__).joinpath("cpu_kernels.c").read_text()
"""The kernels' C source (``cpu_kernels.c`` beside this module)."""

KERNELS = ("ssd_scan", "selective_scan", "mamba2_scans", "gated_rms_norm", "mamba1_conv", "mamba1_scans")
"""The functions the library exports."""

MAX_STATE = 4096
"""headdim x d_state the kernel's state buffer holds (64 x 64); larger mixers run PyTorch."""
MAX_HEADDIM = 256


def _cache_dir() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(root) / "aloha_gpa"


def _compile(compiler: str, source: str, flags: list[str]) -> Path:
    """The shared library of ``source`` (built into the cache once; atomic rename)."""
    version = subprocess.run([compiler, "--version"], capture_output=True, text=True, check=True).stdout
    key = hashlib.sha256("\0".join([source, compiler, version, *flags]).encode()).hexdigest()[:16]
    library = _cache_dir() / f"scans_{key}.so"
    if library.is_file():
        return library
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as folder:
        source_file, built = Path(folder) / "scans.c", Path(folder) / "scans.so"
        source_file.write_text(source)
        subprocess.run(
            [compiler, *flags, str(source_file), "-o", str(built), "-lm"],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        os.replace(built, library)
    return library


@cache
def _library() -> ctypes.CDLL | None:
    """The loaded kernel, or None (disabled, no compiler, or the build failed: warned once)."""
    if os.environ.get("ALOHA_GPA_CPU_KERNELS", "1") == "0":
        return None
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        return None
    flags = ["-O3", "-ffp-contract=fast", "-shared", "-fPIC", "-std=c11"]
    if platform.system() == "Linux" and platform.machine() == "x86_64":
        flags.append(f"-DCLONES={_CLONES}")
    try:
        try:  # OpenMP where the compiler has it, else the ranges run one after another
            built = _compile(compiler, SOURCE, [*flags, "-fopenmp"])
        except subprocess.CalledProcessError:
            built = _compile(compiler, SOURCE, flags)
        library = ctypes.CDLL(str(built))
    except (OSError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", "") or str(error)
        message = f"the C scan kernels did not build, PyTorch runs the scans ({detail.strip()[:200]})"
        warnings.warn(message, stacklevel=2)
        return None
    return _declare(library)


def _declare(library: ctypes.CDLL) -> ctypes.CDLL:
    """``library`` with the kernels' argument and return types declared."""
    pointer, integer, flag = ctypes.c_void_p, ctypes.c_long, ctypes.c_int
    rows = [pointer, integer, integer]  # a tensor's data and its batch and token strides
    integers = [integer] * 6
    parallel = [pointer, integer, flag]  # work, floats of work per range, threads
    library.ssd_scan.argtypes = [
        *rows, *rows, pointer, *rows, *rows, pointer, *rows, pointer, *integers, flag, *parallel
    ]  # fmt: skip
    library.selective_scan.argtypes = [
        *rows, *rows, pointer, *rows, *rows, *rows, *integers[:4], flag, *parallel
    ]  # fmt: skip
    library.mamba2_scans.argtypes = [*rows, *[pointer] * 5, *rows, *integers, integer, flag, *parallel]
    library.gated_rms_norm.argtypes = [
        pointer, pointer, integer, integer, flag, pointer, ctypes.c_float, pointer, flag, *integers[:4],
        *parallel,
    ]  # fmt: skip
    library.mamba1_conv.argtypes = [*rows, flag, pointer, pointer, pointer, *integers[:4], flag, flag]
    library.mamba1_scans.argtypes = [
        *[pointer] * 5, integer, integer, integer, pointer, pointer, integer, integer, flag, pointer,
        *integers[:4], flag, flag,
    ]  # fmt: skip
    for name in KERNELS:
        getattr(library, name).restype = None
    return library


@torch.compiler.disable  # loads (or builds) a library: run eagerly, not traced
def available() -> bool:
    """Whether :func:`ssd_scan` runs the C kernel here."""
    return _library() is not None


def ssd_fits(headdim: int, d_state: int) -> bool:
    """Whether a head's (headdim, d_state) state fits the SSD kernels' buffers."""
    return headdim <= MAX_HEADDIM and headdim * d_state <= MAX_STATE


def norm_fits(group: int, channels: int) -> bool:
    """Whether :func:`gated_rms_norm` takes groups of ``group`` of ``channels`` channels."""
    return group > 0 and group % 16 == 0 and channels % group == 0


def supports(x: torch.Tensor, B: torch.Tensor) -> bool:
    """Whether the SSD kernel takes these: CPU float32, a head's state within its buffer."""
    on_cpu = x.device.type == "cpu" and x.dtype == B.dtype == torch.float32
    return on_cpu and ssd_fits(x.shape[-1], B.shape[-1])


def _rows(tensor: torch.Tensor, inner: int) -> torch.Tensor:
    """``tensor`` with its last ``inner`` dims laid out contiguously (a token's entries in one
    run, as the kernels read them), copied only where they are not."""
    expected = 1
    for dim in range(tensor.dim() - 1, tensor.dim() - 1 - inner, -1):
        if tensor.shape[dim] > 1 and tensor.stride(dim) != expected:
            return tensor.contiguous()
        expected *= tensor.shape[dim]
    return tensor


def _strided(tensor: torch.Tensor) -> tuple[int, int, int]:
    """A tensor's data pointer and its batch and token strides, as the kernels take them."""
    return tensor.data_ptr(), tensor.stride(0), tensor.stride(1)


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def ssd_scan(
    x: torch.Tensor,
    dt: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    D: torch.Tensor | None,
    reverse: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The SSD recurrence in C: x (b, L, h, p), dt (b, L, h) positive, A (h,), B and C (b, L, g, n),
    D (h,) or None, all float32 on the CPU (:func:`supports`; any strides); ``reverse``
    scanning from the last token to the first. Returns y (b, L, h, p) contiguous and the final
    state (b, h, p, n) (the state after the first token when ``reverse``)."""
    library = _library()
    if library is None:
        raise RuntimeError("ssd_scan: the C kernel is not available here (see cpu_kernels.available())")
    batch, length, heads, headdim = x.shape
    groups, d_state = B.shape[2:]
    x, B, C, dt = _rows(x, 2), _rows(B, 2), _rows(C, 2), _rows(dt, 1)
    A = A.contiguous().float()
    D = None if D is None else D.contiguous().float()
    y = x.new_empty(batch, length, heads, headdim)
    state = x.new_empty(batch, heads, headdim, d_state)
    common = (
        *_strided(x), *_strided(dt), A.data_ptr(), *_strided(B), *_strided(C),
        None if D is None else D.data_ptr(), *_strided(y), state.data_ptr(),
        batch, length, heads, headdim, groups, d_state, int(reverse),
    )  # fmt: skip
    threads = _threads(heads)
    work = x.new_empty(threads, length)  # per range: a head's decays
    library.ssd_scan(*common, work.data_ptr(), length, threads)
    return y, state


def _threads(count: int) -> int:
    """The ranges a kernel splits ``count`` heads, channels or tokens into: one per torch thread."""
    return max(1, min(torch.get_num_threads(), count))


def supports_selective(u: torch.Tensor, B: torch.Tensor) -> bool:
    """Whether :func:`selective_scan` takes these: CPU float32."""
    return u.device.type == "cpu" and u.dtype == B.dtype == torch.float32


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def selective_scan(
    u: torch.Tensor, delta: torch.Tensor, A: torch.Tensor, B: torch.Tensor, C: torch.Tensor, reverse: bool
) -> torch.Tensor:
    """The Mamba-1 scan in C: u and delta (b, L, d) (delta positive), A (d, n), B and C (b, L, n),
    all float32 on the CPU (:func:`supports_selective`; any strides); ``reverse`` scans
    from the last token to the first. Returns y (b, L, d) = C_t . h_t, without D or the gate."""
    library = _library()
    if library is None:
        raise RuntimeError("selective_scan: the C kernel is not available here (see cpu_kernels.available())")
    batch, length, channels = u.shape
    u, delta, B, C = (_rows(t, 1) for t in (u, delta, B, C))
    A_t = A.float().t().contiguous()
    y = u.new_empty(batch, length, channels)
    common = (*_strided(u), *_strided(delta), A_t.data_ptr(), *_strided(B), *_strided(C), *_strided(y))
    threads = _threads(channels)
    stride = A.shape[1] * -(-channels // threads)  # per range: N x its channels
    work = u.new_empty(threads, stride)
    library.selective_scan(
        *common, batch, length, channels, A.shape[1], int(reverse), work.data_ptr(), stride, threads
    )
    return y


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def mamba2_scans(
    xbc: torch.Tensor,
    dt: torch.Tensor,
    taps: torch.Tensor,
    bias: torch.Tensor,
    A: torch.Tensor,
    D: torch.Tensor,
    *,
    heads: int,
    groups: int,
    d_state: int,
) -> torch.Tensor:
    """A Mamba-2 mixer's convs, SiLU, scans and skips in C, both directions at once: xbc (b, L,
    conv_dim) the in_proj's x, B, C columns (any strides), dt (directions, b, L, heads) with the
    softplus applied, taps (directions, width, conv_dim), bias (directions, conv_dim), A and D
    (directions, heads), all float32 on the CPU; direction 1, where given, is the flipped
    sequence's (anti-causal conv, scan from the last token). Returns the directions' mean y
    (b, L, heads * headdim) before the gated norm."""
    library = _library()
    if library is None:
        raise RuntimeError("mamba2_scans: the C kernel is not available here (see cpu_kernels.available())")
    batch, length, conv_dim = xbc.shape
    headdim = (conv_dim - 2 * groups * d_state) // heads
    directions, width = taps.shape[:2]
    xbc = _rows(xbc, 1)
    dt, taps, bias, A, D = (t.float().contiguous() for t in (dt, taps, bias, A, D))
    y = xbc.new_empty(batch, length, heads * headdim)
    shape = (batch, length, heads, headdim, groups, d_state, width, directions)
    common = (*_strided(xbc), dt.data_ptr(), taps.data_ptr(), bias.data_ptr(), A.data_ptr(), D.data_ptr())
    threads = _threads(heads)
    stride = length * (2 * groups * d_state + 17)  # per range: the B, C conv outputs, decays, a block's x
    work = xbc.new_empty(threads, stride)
    library.mamba2_scans(*common, *_strided(y), *shape, work.data_ptr(), stride, threads)
    return y


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def gated_rms_norm(
    y: torch.Tensor,
    z: torch.Tensor,
    weight: torch.Tensor,
    eps: float,
    group: int,
    out_dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Mamba-2's gated RMSNorm in C: rmsnorm(y * silu(z)) * weight per ``group`` channels
    (:func:`norm_fits`), y (b, L, d) float32, z (b, L, d) float32 or bfloat16 (any strides);
    out in ``out_dtype``, float32 or bfloat16 (rounded to nearest even, as ``.to()``)."""
    library = _library()
    if library is None:
        raise RuntimeError("gated_rms_norm: the C kernel is not available here (see cpu_kernels.available())")
    if not norm_fits(group, y.shape[-1]) or out_dtype not in (torch.float32, torch.bfloat16):
        raise ValueError(
            f"gated_rms_norm: expected groups of a multiple of 16 channels dividing {y.shape[-1]} and a "
            f"float32 or bfloat16 output, got group {group} and {out_dtype}"
        )
    if z.dtype not in (torch.float32, torch.bfloat16):
        z = z.float()
    y, z, weight = y.float().contiguous(), _rows(z, 1), weight.float().contiguous()
    batch, length, channels = y.shape
    out = y.new_empty(y.shape, dtype=out_dtype)
    common = (
        y.data_ptr(), z.data_ptr(), z.stride(0), z.stride(1), int(z.dtype == torch.bfloat16),
        weight.data_ptr(), eps, out.data_ptr(), int(out_dtype == torch.bfloat16),
        batch, length, channels, group,
    )  # fmt: skip
    threads = _threads(length)
    work = y.new_empty(threads, channels)  # per range: one token's gated values
    library.gated_rms_norm(*common, work.data_ptr(), channels, threads)
    return out


def mamba1_fits(channels: int, d_state: int) -> bool:
    """Whether :func:`mamba1_conv` and :func:`mamba1_scans` take a Mamba-1 mixer of ``channels``
    (d_inner) channels and ``d_state`` state entries per channel."""
    return channels % 16 == 0 and 1 <= d_state <= 16


def _row_source(tensor: torch.Tensor) -> tuple[torch.Tensor, int]:
    """``tensor`` as rows the kernels read (float32 or bfloat16, channels contiguous) and its
    bfloat16 flag."""
    if tensor.dtype not in (torch.float32, torch.bfloat16):
        tensor = tensor.float()
    return _rows(tensor, 1), int(tensor.dtype == torch.bfloat16)


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def mamba1_conv(x: torch.Tensor, taps: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """A Mamba-1 mixer's depthwise convs + SiLU in C, both directions at once: x (b, L, d) float32
    or bfloat16 (any strides), taps (directions, width, d), bias (directions, d) float32;
    direction 1, where given, is anti-causal (the flipped sequence's causal conv). Returns
    (directions, b, L, d) float32."""
    library = _library()
    if library is None:
        raise RuntimeError("mamba1_conv: the C kernel is not available here (see cpu_kernels.available())")
    batch, length, channels = x.shape
    directions, width = taps.shape[:2]
    x, bf16 = _row_source(x)
    taps, bias = taps.float().contiguous(), bias.float().contiguous()
    out = x.new_empty(directions, batch, length, channels, dtype=torch.float32)
    library.mamba1_conv(
        *_strided(x), bf16, taps.data_ptr(), bias.data_ptr(), out.data_ptr(),
        batch, length, channels, width, directions, _threads(channels // 16),
    )  # fmt: skip
    return out


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def mamba1_scans(
    u: torch.Tensor,
    delta: torch.Tensor,
    delta_bias: torch.Tensor,
    A_t: torch.Tensor,
    bc: torch.Tensor,
    b_col: int,
    D: torch.Tensor,
    z: torch.Tensor,
) -> torch.Tensor:
    """A Mamba-1 mixer's selective scans in C, both directions at once, with the softplus of
    delta, the D skip, the mean over directions and the silu(z) gate: u and the raw delta
    (directions, b, L, d), delta_bias and D (directions, d), A_t (directions, N, d) (A
    transposed), bc (directions, b, L, width) holding B at columns ``b_col`` .. + N and C right
    after, all float32; z (b, L, d) float32 or bfloat16 (any strides). Direction 1, where given,
    scans from the last token. Returns y (b, L, d) float32 for ``out_proj``."""
    library = _library()
    if library is None:
        raise RuntimeError("mamba1_scans: the C kernel is not available here (see cpu_kernels.available())")
    directions, batch, length, channels = u.shape
    d_state = A_t.shape[1]
    u, delta, bc, delta_bias, A_t, D = (t.float().contiguous() for t in (u, delta, bc, delta_bias, A_t, D))
    z, bf16 = _row_source(z)
    y = u.new_empty(batch, length, channels)
    library.mamba1_scans(
        u.data_ptr(), delta.data_ptr(), delta_bias.data_ptr(), A_t.data_ptr(), bc.data_ptr(),
        bc.shape[-1], b_col, b_col + d_state, D.data_ptr(), z.data_ptr(), z.stride(0), z.stride(1), bf16,
        y.data_ptr(), batch, length, channels, d_state, directions, _threads(channels // 16),
    )  # fmt: skip
    return y


def direction_parameters(
    owner: object,
    convs: list[torch.nn.Conv1d],
    A_logs: list[torch.Tensor],
    D: list[torch.Tensor],
    dt_bias: list[torch.Tensor],
    A_pattern: str = "r ... -> r ...",
) -> tuple[torch.Tensor, ...]:
    """A mixer's per-direction parameters stacked in float32 as the kernels take them: conv taps
    (directions, width, channels), conv biases (directions, channels), A = -exp(A_log) (directions,
    ...; laid out by the einops ``A_pattern``), D and dt biases (directions, ...). Kept on
    ``owner`` and built again only when one of them changes (an optimizer step, a loaded state
    dict, a move: :func:`~aloha_gpa.models.bf16_weights.tensor_stamp`)."""
    stamp = tensor_stamp([*(c.weight for c in convs), *(c.bias for c in convs), *A_logs, *D, *dt_bias])
    if getattr(owner, "_kernel_stamp", None) != stamp:
        with torch.no_grad():
            stacks = (
                torch.stack([rearrange(conv.weight, "c 1 w -> w c") for conv in convs]),
                torch.stack([conv.bias for conv in convs]),
                rearrange(-torch.exp(torch.stack(A_logs)), A_pattern),
                torch.stack(D),
                torch.stack(dt_bias),
            )
            owner._kernel_pack = tuple(t.float().contiguous() for t in stacks)
        owner._kernel_stamp = stamp
    return owner._kernel_pack
