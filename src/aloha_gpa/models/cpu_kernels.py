"""C kernels of the Mamba-1 and Mamba-2 scans (and Mamba-2's gated norm) at inference, compiled on
first use where a C compiler is.

Without autograd a scan needs neither blocks of saved states nor chunks: the state is decayed and
driven token by token and read out at once. The Mamba-2 (SSD) kernel keeps a (headdim, d_state)
state per head, ``h_t = exp(dt_t A) h_{t-1} + dt_t x_t B_t``, ``y_t = h_t C_t + D x_t``; the
Mamba-1 kernel a (d_state, d_inner) state with a decay per channel and state entry,
``h_t = exp(delta_t A) h_{t-1} + delta_t u_t B_t``, ``y_t = C_t h_t``, with an exp written so the
channel loop vectorises; for ``Mamba2`` also one kernel for both directions' convs, SiLU, scans
and skips, and one for its gated RMSNorm. Each is one pass over the sequence, where the PyTorch
scans run tens of small kernels and passes over memory per block or chunk. They read strided rows
(slices of the projections, no copies), scan forwards or backwards (the second direction of a
bidirectional mixer, no flips), and split heads, channels or tokens over
``torch.get_num_threads()`` Python threads (``ctypes`` releases the GIL). Results equal the
float64 references to ~1e-7 relative (tested).

They are built with the system's C compiler (``$CC`` or ``cc``; ``-O3``, clones for AVX-512,
AVX2 and plain x86-64 picked at load time on x86-64 Linux) into ``$XDG_CACHE_HOME/aloha_gpa``
(default ``~/.cache/aloha_gpa``), once per source and compiler. Where that fails, or with
``ALOHA_GPA_CPU_KERNELS=0``, :func:`available` is false and the callers run PyTorch; training
(autograd) always runs PyTorch: no gradients are computed here.
"""

from __future__ import annotations

import ctypes
import hashlib
import itertools
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from concurrent.futures import ThreadPoolExecutor
from functools import cache
from pathlib import Path

import torch

_CLONES = '__attribute__((target_clones("avx512f", "avx2", "default")))'

SOURCE = r"""
#include <math.h>
#include <string.h>

#define MAX_STATE 4096  /* headdim * d_state */

/* One token of one head's SSD recurrence: the state s (N, P) decays by exp(d a) and takes
   d x B; out = s C + d_skip x. */
static inline void ssd_step(float *restrict s, const float *restrict x, const float *b,
                            const float *c, float d, float a, float d_skip, long P, long N,
                            float *restrict out) {
    float decay = expf(d * a);
    for (long p = 0; p < P; p++) out[p] = d_skip * x[p];
    for (long n = 0; n < N; n++) {
        float drive = d * b[n], read = c[n];
        float *restrict sn = s + n * P;
        for (long p = 0; p < P; p++) {
            sn[p] = decay * sn[p] + drive * x[p];
            out[p] += read * sn[p];
        }
    }
}

/* One direction of the SSD recurrence for heads [h_begin, h_end) of every batch row.
   x[b, t, h * P + p], dt[b, t, h] (softplus applied), B, C[b, t, g * N + n] (rows strided),
   y[b, t, h * P + p] (contiguous), state[b, h, p, n] (the final state, contiguous). */
CLONES
void ssd_scan(const float *x, long x_b, long x_t, const float *dt, long dt_b, long dt_t,
              const float *A, const float *B, long b_b, long b_t, const float *C, long c_b, long c_t,
              const float *D, float *y, long y_b, long y_t, float *state,
              long batch, long L, long H, long P, long G, long N, int reverse,
              long h_begin, long h_end) {
    float s[MAX_STATE];
    float out[256];
    long per_group = H / G;
    for (long b = 0; b < batch; b++) {
        for (long h = h_begin; h < h_end; h++) {
            long g = h / per_group;
            float a_h = A[h];
            float d_h = D ? D[h] : 0.0f;
            memset(s, 0, sizeof(float) * (size_t)(N * P));
            for (long step = 0; step < L; step++) {
                long t = reverse ? L - 1 - step : step;
                const float *restrict xt = x + b * x_b + t * x_t + h * P;
                const float *bt = B + b * b_b + t * b_t + g * N;
                const float *ct = C + b * c_b + t * c_t + g * N;
                float d = dt[b * dt_b + t * dt_t + h];
                ssd_step(s, xt, bt, ct, d, a_h, d_h, P, N, out);
                memcpy(y + b * y_b + t * y_t + h * P, out, sizeof(float) * (size_t)P);
            }
            float *final = state + (b * H + h) * P * N;
            for (long p = 0; p < P; p++)
                for (long n = 0; n < N; n++) final[p * N + n] = s[n * P + p];
        }
    }
}

/* exp clamped to [-87, 88] (Cephes' expf: range reduction by ln 2, a degree-6 polynomial; ~1e-7 relative),
   without calls or branches so the channel loop below vectorises: n = round(x / ln 2) by adding
   1.5 * 2^23, whose low mantissa bits then hold n, and 2^n built in the exponent field. Below -87
   it returns exp(-87) ~ 1.6e-38 instead of a denormal or 0: an absolute error under 2e-38. */
static inline float exp_clamped(float x) {
    x = x > -87.0f ? x : -87.0f;
    x = x < 88.0f ? x : 88.0f;
    float shifted = x * 1.44269504088896341f + 12582912.0f;
    float n = shifted - 12582912.0f;
    float r = x - n * 0.693359375f + n * 2.12194440e-4f;
    float p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    float e = p * r * r + r + 1.0f;
    int bits;
    memcpy(&bits, &shifted, sizeof bits);
    bits = (bits - 0x4B400000 + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return e * scale;
}

static inline float silu(float v) { return v / (1.0f + exp_clamped(-v)); }

/* The Mamba-1 selective scan for channels [d_begin, d_end) of every batch row: h (N, channels) per
   row, h_t = exp(delta_t A) h_prev + delta_t u_t B_t, y_t = sum_n C_t,n h_t,n. u, delta, y rows
   (b, t, channel) and B, C rows (b, t, n), each with its own strides; At is A transposed,
   (N, d_inner) contiguous;
   ``work`` holds N * channels floats. */
CLONES
void selective_scan(const float *u, long u_b, long u_t, const float *delta, long dl_b, long dl_t,
                    const float *At, const float *B, long b_b, long b_t, const float *C, long c_b,
                    long c_t, float *y, long y_b, long y_t, float *work,
                    long batch, long L, long d_inner, long N, int reverse, long d_begin, long d_end) {
    long width = d_end - d_begin;
    for (long b = 0; b < batch; b++) {
        memset(work, 0, sizeof(float) * (size_t)(N * width));
        for (long step = 0; step < L; step++) {
            long t = reverse ? L - 1 - step : step;
            const float *restrict ut = u + b * u_b + t * u_t + d_begin;
            const float *restrict dl = delta + b * dl_b + t * dl_t + d_begin;
            const float *bt = B + b * b_b + t * b_t, *ct = C + b * c_b + t * c_t;
            float *restrict yt = y + b * y_b + t * y_t + d_begin;
            for (long d = 0; d < width; d++) yt[d] = 0.0f;
            for (long n = 0; n < N; n++) {
                const float *restrict an = At + n * d_inner + d_begin;
                float *restrict hn = work + n * width;
                float bn = bt[n], cn = ct[n];
                for (long d = 0; d < width; d++) {
                    hn[d] = exp_clamped(dl[d] * an[d]) * hn[d] + dl[d] * ut[d] * bn;
                    yt[d] += cn * hn[d];
                }
            }
        }
    }
}

/* The causal depthwise conv (reverse: anti-causal) of channel block [c0, c0 + count) at token t
   of rows xbc (token stride x_t), plus bias, through SiLU, into out[0 .. count). */
static inline void conv_silu(const float *xbc, long x_t, long L, long t, int reverse, long c0,
                             long count, const float *taps, const float *bias, long width,
                             long conv_dim, float *restrict out) {
    for (long c = 0; c < count; c++) out[c] = bias[c0 + c];
    for (long j = 0; j < width; j++) {
        long shift = width - 1 - j, source = reverse ? t + shift : t - shift;
        if (source < 0 || source >= L) continue;
        const float *restrict row = xbc + source * x_t + c0, *restrict tap = taps + j * conv_dim + c0;
        for (long c = 0; c < count; c++) out[c] += tap[c] * row[c];
    }
    for (long c = 0; c < count; c++) out[c] = silu(out[c]);
}

/* A bidirectional (directions = 2) or causal Mamba-2 mixer's scans for heads [h_begin, h_end) of
   every batch row, from the in_proj rows xbc[b, t, conv_dim] (x, then B, then C): per direction
   the depthwise conv + SiLU (direction 1 anti-causal: the flipped sequence's causal conv), the SSD
   recurrence (direction 1 from the last token) with dt[dir, b, t, h] (softplus applied) and the D
   skip; y[b, t, h * P + p] gets the mean of the directions. taps (dir, width, conv_dim), bias
   (dir, conv_dim), A and D (dir, H); work holds L * 2 * G * N floats. */
CLONES
void mamba2_scans(const float *xbc, long x_b, long x_t, const float *dt, const float *taps,
                  const float *bias, const float *A, const float *D, float *y, long y_b, long y_t,
                  float *work, long batch, long L, long H, long P, long G, long N, long width,
                  int directions, long h_begin, long h_end) {
    float s[MAX_STATE], x[256], out[256];
    long per_group = H / G, conv_dim = H * P + 2 * G * N, bc = 2 * G * N;
    float scale = 1.0f / (float)directions;
    for (long b = 0; b < batch; b++) {
        const float *rows = xbc + b * x_b;
        for (int dir = 0; dir < directions; dir++) {
            const float *tp = taps + dir * width * conv_dim, *bs = bias + dir * conv_dim;
            for (long t = 0; t < L; t++)
                conv_silu(rows, x_t, L, t, dir, H * P, bc, tp, bs, width, conv_dim, work + t * bc);
            for (long h = h_begin; h < h_end; h++) {
                long g = h / per_group;
                float a_h = A[dir * H + h], d_h = D[dir * H + h];
                memset(s, 0, sizeof(float) * (size_t)(N * P));
                for (long step = 0; step < L; step++) {
                    long t = dir ? L - 1 - step : step;
                    conv_silu(rows, x_t, L, t, dir, h * P, P, tp, bs, width, conv_dim, x);
                    const float *bt = work + t * bc + g * N, *ct = work + t * bc + G * N + g * N;
                    float d = dt[((dir * batch + b) * L + t) * H + h];
                    ssd_step(s, x, bt, ct, d, a_h, d_h, P, N, out);
                    float *restrict yt = y + b * y_b + t * y_t + h * P;
                    if (dir == 0)
                        for (long p = 0; p < P; p++) yt[p] = scale * out[p];
                    else
                        for (long p = 0; p < P; p++) yt[p] += scale * out[p];
                }
            }
        }
    }
}

/* Mamba-2's gated RMSNorm for tokens [t_begin, t_end) of every batch row: per group of ``group``
   channels, g = y * silu(z), out = g / sqrt(mean(g^2) + eps) * weight. y and out (b, t, d)
   contiguous float32; z rows strided, float32 or (z_bf16) bfloat16. */
CLONES
void gated_rms_norm(const float *y, const void *z, long z_b, long z_t, int z_bf16,
                    const float *weight, float eps, float *out, long batch, long L, long d,
                    long group, long t_begin, long t_end) {
    for (long b = 0; b < batch; b++) {
        for (long t = t_begin; t < t_end; t++) {
            const float *restrict yt = y + (b * L + t) * d;
            float *restrict ot = out + (b * L + t) * d;
            long offset = b * z_b + t * z_t;
            if (z_bf16) {  /* bfloat16 is the high half of a float32 */
                const unsigned short *restrict zt = (const unsigned short *)z + offset;
                for (long c = 0; c < d; c++) {
                    unsigned int bits = (unsigned int)zt[c] << 16;
                    memcpy(ot + c, &bits, sizeof bits);
                }
            } else {
                memcpy(ot, (const float *)z + offset, sizeof(float) * (size_t)d);
            }
            for (long c = 0; c < d; c++) ot[c] = yt[c] * silu(ot[c]);
            for (long first = 0; first < d; first += group) {
                float squares = 0.0f;
                for (long c = first; c < first + group; c++) squares += ot[c] * ot[c];
                float scale = 1.0f / sqrtf(squares / (float)group + eps);
                for (long c = first; c < first + group; c++) ot[c] = ot[c] * scale * weight[c];
            }
        }
    }
}
"""
"""The kernel (``CLONES`` is replaced by the target clones where supported)."""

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
    flags = ["-O3", "-shared", "-fPIC", "-std=c11"]
    clones = _CLONES if platform.system() == "Linux" and platform.machine() == "x86_64" else ""
    try:
        library = ctypes.CDLL(str(_compile(compiler, SOURCE.replace("CLONES", clones), flags)))
    except (OSError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", "") or str(error)
        message = f"the C scan kernels did not build, PyTorch runs the scans ({detail.strip()[:200]})"
        warnings.warn(message, stacklevel=2)
        return None
    pointer, integer, flag = ctypes.c_void_p, ctypes.c_long, ctypes.c_int
    rows = [pointer, integer, integer]  # a tensor's data and its batch and token strides
    integers = [integer] * 6
    library.ssd_scan.argtypes = [
        *rows, *rows, pointer, *rows, *rows, pointer, *rows, pointer, *integers, flag, integer, integer
    ]  # fmt: skip
    library.selective_scan.argtypes = [
        *rows, *rows, pointer, *rows, *rows, *rows, pointer, *integers[:4], flag, integer, integer
    ]  # fmt: skip
    library.mamba2_scans.argtypes = [
        *rows, *[pointer] * 5, *rows, pointer, *integers, integer, flag, integer, integer
    ]  # fmt: skip
    library.gated_rms_norm.argtypes = [
        pointer, pointer, integer, integer, flag, pointer, ctypes.c_float, pointer, *integers[:6]
    ]  # fmt: skip
    for name in ("ssd_scan", "selective_scan", "mamba2_scans", "gated_rms_norm"):
        getattr(library, name).restype = None
    return library


@cache
def _pool(workers: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="aloha_gpa_scan")


@torch.compiler.disable  # loads (or builds) a library: run eagerly, not traced
def available() -> bool:
    """Whether :func:`ssd_scan` runs the C kernel here."""
    return _library() is not None


def ssd_fits(headdim: int, d_state: int) -> bool:
    """Whether a head's (headdim, d_state) state fits the SSD kernels' buffers."""
    return headdim <= MAX_HEADDIM and headdim * d_state <= MAX_STATE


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
    _split(library.ssd_scan, common, heads, lambda first, last: ())
    return y, state


def _split(function, common: tuple, count: int, extra) -> None:
    """``function(*common, *extra(first, last), first, last)`` over ``count`` heads or channels,
    cut into ``torch.get_num_threads()`` ranges run in parallel (ctypes releases the GIL)."""
    workers = max(1, min(torch.get_num_threads(), count))
    bounds = [count * i // workers for i in range(workers + 1)]
    calls = [(*common, *extra(first, last), first, last) for first, last in itertools.pairwise(bounds)]
    if workers == 1:
        function(*calls[0])
        return
    for future in [_pool(workers).submit(function, *arguments) for arguments in calls]:
        future.result()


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
    shape = (batch, length, channels, A.shape[1], int(reverse))
    work = [u.new_empty(A.shape[1] * channels)]  # per range: N x its channels, kept alive here

    def scratch(first: int, last: int) -> tuple:
        work.append(u.new_empty(A.shape[1] * (last - first)))
        return (work[-1].data_ptr(), *shape)

    _split(library.selective_scan, common, channels, scratch)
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
    work: list[torch.Tensor] = []  # per range: the B, C conv outputs, kept alive here

    def scratch(first: int, last: int) -> tuple:
        work.append(xbc.new_empty(length * 2 * groups * d_state))
        return (*_strided(y), work[-1].data_ptr(), *shape)

    _split(library.mamba2_scans, common, heads, scratch)
    return y


@torch.compiler.disable  # a ctypes call: opaque to the compiler
def gated_rms_norm(
    y: torch.Tensor, z: torch.Tensor, weight: torch.Tensor, eps: float, group: int
) -> torch.Tensor:
    """Mamba-2's gated RMSNorm in C: rmsnorm(y * silu(z)) * weight per ``group`` channels, y
    (b, L, d) float32, z (b, L, d) float32 or bfloat16 (any strides), float32 out."""
    library = _library()
    if library is None:
        raise RuntimeError("gated_rms_norm: the C kernel is not available here (see cpu_kernels.available())")
    if z.dtype not in (torch.float32, torch.bfloat16):
        z = z.float()
    y, z, weight = y.contiguous(), _rows(z, 1), weight.float().contiguous()
    batch, length, channels = y.shape
    out = torch.empty_like(y)
    common = (
        y.data_ptr(), z.data_ptr(), z.stride(0), z.stride(1), int(z.dtype == torch.bfloat16),
        weight.data_ptr(), eps, out.data_ptr(), batch, length, channels, group,
    )  # fmt: skip
    _split(library.gated_rms_norm, common, length, lambda first, last: ())
    return out
