"""Mamba-2 (Dao & Gu, 2024): the chunked state-space-duality (SSD) scan and the Mamba2 mixer.

The SSD recurrence, per head (scalar decay ``A`` per head, state (headdim, d_state)):

    h_t = exp(dt_t A) h_{t-1} + dt_t x_t ⊗ B_t        y_t = h_t C_t

``ssd_chunked`` evaluates it without a per-token loop: the sequence is cut into chunks; within a
chunk the outputs are a masked, decay-weighted attention-like product (matmuls); each chunk's
contribution to its end state is another matmul; only the chunk states are passed sequentially
(L / chunk steps). Decays between steps are differences of within-chunk cumulative log decays
taken in float64 (``_segsum``), so they keep float32's precision even where a chunk's total decay
is large. Everything is laid out heads-major so each product is one batched matmul without
layout copies. Plain autograd runs through it; time and memory are linear in L for a fixed chunk.
Computed in float32 (float64 stays float64) with autocast off. ``ssd_reference`` is the
sequential oracle. The mixer's default chunk is 32: with d_state 16 on a CPU the within-chunk
part (L x chunk per head) dominates, and 32 measured fastest (13 ms per direction at 2402 tokens
vs 18 at 64 and 15 at 16, 2 threads).

Shapes follow ``mamba_ssm.ops.triton.ssd_combined.mamba_chunk_scan_combined``: x (b, L, h, p),
dt (b, L, h), A (h,), B and C (b, L, g, n) with g groups (heads ``i * h/g ... (i+1) * h/g - 1``
share group i), states (b, h, p, n). With ``mamba_ssm`` and Triton installed, CUDA tensors use
that fused kernel instead (not exercised by this project's CPU tests). For inference on the CPU
(no autograd) the C kernels of ``models.cpu_kernels`` run the recurrence, and ``Mamba2`` does its
convs, scans and skips in one kernel call where they are available.

``Mamba2`` keeps ``mamba_ssm``'s ``Mamba2`` parameter names and initialisation.
"""

from __future__ import annotations

import math
from functools import cache

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from torch import nn

from aloha_gpa.models import cpu_kernels
from aloha_gpa.models.mamba import _compute_dtype, depthwise_conv


def _check_ssd_shapes(
    x: torch.Tensor,
    dt: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    chunk: int,
    initial_state: torch.Tensor | None,
) -> None:
    batch, length, heads, headdim = x.shape if x.dim() == 4 else (0, 0, 0, 0)
    ok = (
        x.dim() == 4
        and dt.shape == (batch, length, heads)
        and A.shape == (heads,)
        and B.dim() == 4
        and B.shape[:2] == (batch, length)
        and C.shape == B.shape
        and heads % B.shape[2] == 0
        and (initial_state is None or initial_state.shape == (batch, heads, headdim, B.shape[3]))
    )
    if not ok:
        state = None if initial_state is None else tuple(initial_state.shape)
        raise ValueError(
            "ssd: expected x (b, L, h, p), dt (b, L, h), A (h,), B, C (b, L, g, n) with g dividing h, "
            f"initial_state (b, h, p, n); got x {tuple(x.shape)}, dt {tuple(dt.shape)}, "
            f"A {tuple(A.shape)}, B {tuple(B.shape)}, C {tuple(C.shape)}, initial_state {state}"
        )
    if chunk < 1:
        raise ValueError(f"ssd: chunk must be >= 1, got {chunk}")


def ssd_reference(
    x: torch.Tensor,
    dt: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    chunk: int,
    initial_state: torch.Tensor | None = None,
    D: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Token-by-token float64 oracle for :func:`ssd_chunked` (takes its arguments; ``chunk`` is
    only validated).

    Returns y (b, L, h, p) and the final state (b, h, p, n), both float64.
    """
    _check_ssd_shapes(x, dt, A, B, C, chunk, initial_state)
    x, dt, A, B, C = (t.double() for t in (x, dt, A, B, C))
    heads, groups = x.shape[2], B.shape[2]
    B = repeat(B, "b l g n -> b l (g r) n", r=heads // groups)
    C = repeat(C, "b l g n -> b l (g r) n", r=heads // groups)
    state = x.new_zeros(*x.shape[:1], *x.shape[2:], B.shape[-1])
    if initial_state is not None:
        state = initial_state.double()
    outputs = []
    for t in range(x.shape[1]):
        decay = torch.exp(dt[:, t] * A)[..., None, None]  # (b, h, 1, 1)
        drive = torch.einsum("bh,bhp,bhn->bhpn", dt[:, t], x[:, t], B[:, t])
        state = decay * state + drive
        outputs.append(torch.einsum("bhpn,bhn->bhp", state, C[:, t]))
    y = torch.stack(outputs, dim=1)
    return (y if D is None else y + x * D.double()[:, None]), state


def _segsum(cumulative: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """(..., T) within-chunk cumulative log decays (float64) -> (..., T, T) decays
    exp(a_{j+1} + ... + a_i) in ``dtype`` for j <= i, 0 above the diagonal.

    A difference of cumulative sums in log space, never a ratio of exp()s, so a decay that
    underflows over the chunk still gives exact short segments; the sums are float64 so the
    difference keeps float32's precision even when the chunk's total log decay is large.
    """
    size = cumulative.shape[-1]
    causal = torch.ones(size, size, dtype=torch.bool, device=cumulative.device).tril()
    difference = (cumulative[..., :, None] - cumulative[..., None, :]).to(dtype)
    return torch.where(causal, difference, -math.inf).exp_()


def _scaled_heads_major(x: torch.Tensor, dt: torch.Tensor, padded: int, differentiable: bool) -> torch.Tensor:
    """dt x as a contiguous (b, h, padded, p) tensor, zero past x's length (padded steps have
    dt = 0: no decay and no input, so the final state is unchanged). Without autograd it is one
    pass, written in place; ``out=`` has no gradient, so with autograd it pads and copies."""
    batch, length, heads, headdim = x.shape
    if differentiable:
        scaled = F.pad(x * dt[..., None], (0, 0, 0, 0, 0, padded - length))
        return rearrange(scaled, "b l h p -> b h l p").contiguous()
    inputs = x.new_zeros(batch, heads, padded, headdim)
    torch.mul(x, dt[..., None], out=inputs.transpose(1, 2)[:, :length])
    return inputs


def _entering_states(
    chunk_states: torch.Tensor, chunk_decay: torch.Tensor, initial_state: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The state entering each chunk (b, g, r, c, p, n) and the final state (b, g, r, p, n), from
    each chunk's own end state (b, g, r, c, p, n) and total decay (b, g, r, c): L / chunk steps."""
    state = torch.zeros_like(chunk_states[:, :, :, 0]) if initial_state is None else initial_state
    entering = []
    for index in range(chunk_states.shape[3]):
        entering.append(state)
        state = torch.addcmul(chunk_states[:, :, :, index], chunk_decay[..., index, None, None], state)
    return torch.stack(entering, dim=3), state


def _with_skip(
    y: torch.Tensor, x: torch.Tensor, D: torch.Tensor | None, differentiable: bool
) -> torch.Tensor:
    """y + D x as a contiguous (b, L, h, p) tensor: one pass (``out=``) without autograd."""
    if differentiable:
        return y.contiguous() if D is None else y + x * D[:, None]
    if D is None:
        return x.new_empty(x.shape).copy_(y)
    return torch.addcmul(y, x, D[:, None], out=x.new_empty(x.shape))


def _ssd(
    x: torch.Tensor,
    dt: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    chunk: int,
    initial_state: torch.Tensor | None,
    D: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The chunked SSD on already-cast tensors (see the module docstring).

    Works heads-major, (b, g, r, c, t, p) for the inputs and outputs (g groups of r heads, c
    chunks of t steps), so every product below is a plain batched matmul with no layout copies;
    the per-step factors (decays, dt) are folded into the small B and C (n wide) rather than
    into the p-wide inputs and outputs, and the only full passes over x are the dt-scaled copy
    into the padded heads-major buffer and the final write with the D skip.
    """
    length, groups = x.shape[1], B.shape[2]
    padded = length + (-length % chunk)
    split = {"t": chunk, "g": groups}
    differentiable = torch.is_grad_enabled() and any(
        t.requires_grad for t in (x, dt, A, B, C, D, initial_state) if t is not None
    )
    inputs = rearrange(
        _scaled_heads_major(x, dt, padded, differentiable), "b (g r) (c t) p -> b g r c t p", **split
    )
    dt, B, C = (F.pad(t, (0, 0) * (t.dim() - 2) + (0, padded - length)) for t in (dt, B, C))
    cumulative = rearrange(dt * A, "b (c t) (g r) -> b g r c t", **split).cumsum(dim=-1, dtype=torch.float64)
    B = rearrange(B, "b (c t) g n -> b g 1 c t n", t=chunk)
    C = rearrange(C, "b (c t) g n -> b g 1 c t n", t=chunk)

    # 1. Within each chunk: y_i = sum_{j <= i} (C_i . B_j) exp(a_{j+1} + ... + a_i) dt_j x_j.
    scores = C @ B.mT  # (b, g, 1, c, t, t), shared by the group's heads
    y = (_segsum(cumulative, x.dtype) * scores) @ inputs

    # 2. Each chunk's own inputs carried to its end state: sum_j exp(a_{j+1} + ... + a_T) x_j B_j.
    to_end = (cumulative[..., -1:] - cumulative).to(x.dtype).exp()  # (b, g, r, c, t)
    chunk_states = inputs.mT @ (B * to_end[..., None])  # (b, g, r, c, p, n)

    # 3. The short recurrence over chunk states: the state entering each chunk.
    chunk_decay = cumulative[..., -1].to(x.dtype).exp()  # (b, g, r, c)
    if initial_state is not None:
        initial_state = rearrange(initial_state, "b (g r) p n -> b g r p n", g=groups)
    entering, state = _entering_states(chunk_states, chunk_decay, initial_state)

    # 4. The entering states' contribution to each output, decayed from the chunk's start.
    from_start = cumulative.to(x.dtype).exp()[..., None]  # (b, g, r, c, t, 1)
    carried = C * from_start  # (b, g, r, c, t, n)
    y = torch.baddbmm(  # y + carried @ entering^T in one kernel, over (b g r c) as one batch
        y.flatten(0, 3), carried.flatten(0, 3), entering.flatten(0, 3).mT
    ).view(y.shape)
    y = rearrange(y, "b g r c t p -> b (c t) (g r) p")[:, :length]
    return _with_skip(y, x, D, differentiable), rearrange(state, "b g r p n -> b (g r) p n")


@cache
def _cuda_chunk_scan():
    """mamba_ssm's fused Triton SSD when installed (CUDA only), else None. Untested here."""
    try:
        from mamba_ssm.ops.triton.ssd_combined import mamba_chunk_scan_combined
    except Exception:  # not installed, or no working Triton / CUDA
        return None
    return mamba_chunk_scan_combined


@torch.compiler.disable  # compiled, the chunked scan ran slower than eager
def ssd_chunked(
    x: torch.Tensor,
    dt: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    chunk: int,
    initial_state: torch.Tensor | None = None,
    D: torch.Tensor | None = None,
    *,
    reverse: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Chunked SSD scan: y (b, L, h, p) in x's dtype (plus the skip ``D`` (h,) times x, when
    given) and the final state (b, h, p, n) in float32 (float64 for float64 x). ``dt`` must
    already be positive (softplus applied); any L works. ``reverse`` scans from the last token to
    the first (as flipping the inputs along L, scanning and flipping y back).

    Without autograd, on the CPU in float32 and without an initial state, the C kernel of
    ``models.cpu_kernels`` runs the same recurrence token by token where it is available."""
    _check_ssd_shapes(x, dt, A, B, C, chunk, initial_state)
    compute = _compute_dtype(x.dtype)
    with torch.autocast(device_type=x.device.type, enabled=False):
        x32, dt, A, B, C = (t.to(compute) for t in (x, dt, A, B, C))
        differentiable = torch.is_grad_enabled() and any(
            t.requires_grad for t in (x, dt, A, B, C, D, initial_state) if t is not None
        )
        kernel = initial_state is None and not differentiable and cpu_kernels.supports(x32, B)
        if kernel and cpu_kernels.available():
            y, final = cpu_kernels.ssd_scan(x32, dt, A, B, C, D, reverse)
            return y.to(x.dtype), final
        if reverse:
            x32, dt, B, C = (t.flip(1) for t in (x32, dt, B, C))
        fused = _cuda_chunk_scan() if x.is_cuda else None
        if fused is not None:
            settings = {"D": D, "initial_states": initial_state, "return_final_states": True}
            y, final = fused(x32, dt, A, B, C, chunk, **settings)
        else:
            state = None if initial_state is None else initial_state.to(compute)
            y, final = _ssd(x32, dt, A, B, C, chunk, state, None if D is None else D.to(compute))
    return (y.flip(1) if reverse else y).to(x.dtype), final


class RMSNormGated(nn.Module):
    """``mamba_ssm``'s gated RMSNorm (gate before norm): rmsnorm(y * silu(z)) * weight, per group
    of ``group_size`` channels, computed in float32 and returned in y's dtype."""

    def __init__(self, d: int, eps: float = 1e-5, group_size: int | None = None) -> None:
        super().__init__()
        self.eps, self.group_size = eps, group_size or d
        self.weight = nn.Parameter(torch.ones(d))

    def forward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        gated = rearrange(y.float() * F.silu(z.float()), "... (g k) -> ... g k", k=self.group_size)
        normed = gated * torch.rsqrt(gated.square().mean(-1, keepdim=True) + self.eps)
        return (rearrange(normed, "... g k -> ... (g k)") * self.weight.float()).to(y.dtype)


class Mamba2(nn.Module):
    """The Mamba-2 mixer (``mamba_ssm.modules.mamba2.Mamba2``): (batch, L, d_model) -> same.

    ``in_proj`` gives [z, x, B, C, dt]; a causal depthwise conv + SiLU runs over [x, B, C]; the
    SSD scan with a scalar decay per head follows, plus the ``D`` skip; then the gated RMSNorm with
    z and ``out_proj``.

    Args:
        d_model: token width.
        d_state: SSM state size N (64 is Mamba-2's usual; smaller, e.g. 16, also works).
        d_conv: width of the causal depthwise convolution.
        expand: d_inner = expand * d_model, which must divide by ``headdim``.
        headdim: channels per head P; nheads = d_inner / headdim.
        ngroups: groups of heads sharing B and C; must divide nheads.
        chunk_size: tokens per chunk of the SSD scan (32: fastest on CPU, see the module docstring).
        bidirectional: also scan the reversed sequence with its own conv1d_b / dt_bias_b /
            A_b_log / D_b (``in_proj`` and ``norm`` are shared) and average the two scans before
            the gated norm; for tokens without a causal order.
        A_init_range: A = -U(A_init_range) per head, stored as ``A_log``.
    """

    def __init__(
        self,
        d_model: int,
        d_state: int = 64,
        d_conv: int = 4,
        expand: int = 2,
        headdim: int = 64,
        ngroups: int = 1,
        chunk_size: int = 32,
        *,
        bidirectional: bool = False,
        A_init_range: tuple[float, float] = (1.0, 16.0),
        dt_min: float = 0.001,
        dt_max: float = 0.1,
        dt_init_floor: float = 1e-4,
    ) -> None:
        super().__init__()
        self.d_model, self.d_state, self.d_conv = d_model, d_state, d_conv
        self.d_inner = expand * d_model
        if self.d_inner % headdim or (self.d_inner // headdim) % ngroups:
            raise ValueError(
                f"Mamba2: d_inner = expand * d_model = {self.d_inner} must divide by headdim={headdim} "
                f"into a number of heads that divides by ngroups={ngroups}"
            )
        self.headdim, self.ngroups, self.chunk_size = headdim, ngroups, chunk_size
        self.nheads = self.d_inner // headdim
        self.bidirectional = bidirectional
        self.conv_dim = self.d_inner + 2 * ngroups * d_state
        self.in_proj = nn.Linear(d_model, self.d_inner + self.conv_dim + self.nheads, bias=False)
        self.act = nn.SiLU()
        for suffix in ("", "_b") if bidirectional else ("",):
            conv = nn.Conv1d(self.conv_dim, self.conv_dim, d_conv, groups=self.conv_dim, padding=d_conv - 1)
            dt = torch.exp(torch.rand(self.nheads) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
            dt = dt.clamp(min=dt_init_floor)
            dt_bias = nn.Parameter(dt + torch.log(-torch.expm1(-dt)))  # softplus(dt_bias) = dt
            A_log = nn.Parameter(torch.log(torch.empty(self.nheads).uniform_(*A_init_range)))
            D = nn.Parameter(torch.ones(self.nheads))
            for parameter in (dt_bias, A_log, D):
                parameter._no_weight_decay = True
            setattr(self, f"conv1d{suffix}", conv)
            setattr(self, f"dt_bias{suffix}", dt_bias)
            setattr(self, "A_log" if not suffix else "A_b_log", A_log)  # as our Mamba's A_b_log
            setattr(self, f"D{suffix}", D)
        self.norm = RMSNormGated(self.d_inner, eps=1e-5, group_size=self.d_inner // ngroups)
        self.out_proj = nn.Linear(self.d_inner, d_model, bias=False)

    def _split_xbc(self, xbc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(..., conv_dim) -> x (..., h, p), B and C (..., g, n)."""
        size = self.ngroups * self.d_state
        x, B, C = torch.split(xbc, [self.d_inner, size, size], dim=-1)
        return (
            rearrange(x, "... (h p) -> ... h p", p=self.headdim),
            rearrange(B, "... (g n) -> ... g n", g=self.ngroups),
            rearrange(C, "... (g n) -> ... g n", g=self.ngroups),
        )

    def _direction(self, xbc: torch.Tensor, dt: torch.Tensor, suffix: str, reverse: bool) -> torch.Tensor:
        """One scan direction: xbc (b, L, conv_dim), raw dt (b, L, h) -> y + D x (b, L, d_inner);
        ``reverse`` is the flipped sequence's direction, computed without flipping."""
        conv = getattr(self, f"conv1d{suffix}")
        x, B, C = self._split_xbc(self.act(depthwise_conv(xbc, conv.weight, conv.bias, reverse=reverse)))
        dt = F.softplus(dt.float() + getattr(self, f"dt_bias{suffix}").float())
        A = -torch.exp(getattr(self, "A_log" if not suffix else "A_b_log").float())
        y, _ = ssd_chunked(x, dt, A, B, C, self.chunk_size, D=getattr(self, f"D{suffix}"), reverse=reverse)
        return rearrange(y, "b l h p -> b l (h p)")

    def _kernel_parameters(self) -> tuple[torch.Tensor, ...]:
        """Both directions' conv taps, conv biases, A, D and dt biases (dirs, h), stacked for the C
        kernel (:func:`cpu_kernels.direction_parameters`)."""
        suffixes = ("", "_b") if self.bidirectional else ("",)
        return cpu_kernels.direction_parameters(
            self,
            [getattr(self, f"conv1d{suffix}") for suffix in suffixes],
            [self.A_log, self.A_b_log] if self.bidirectional else [self.A_log],
            [getattr(self, f"D{suffix}") for suffix in suffixes],
            [getattr(self, f"dt_bias{suffix}") for suffix in suffixes],
        )

    @torch.compiler.disable  # the C kernel: compiled inference calls it eagerly
    def _fused_scans(self, xbc: torch.Tensor, dt: torch.Tensor) -> torch.Tensor:
        """Both directions' convs, scans and skips in one C kernel (inference on the CPU): the
        directions' mean y (b, L, d_inner)."""
        taps, bias, A, D, dt_bias = self._kernel_parameters()
        return cpu_kernels.mamba2_scans(
            xbc.float(),
            F.softplus(dt.float() + dt_bias[:, None, None]),  # (dirs, b, L, h)
            taps,
            bias,
            A,
            D,
            heads=self.nheads,
            groups=self.ngroups,
            d_state=self.d_state,
        )

    def _uses_fused_scans(self, xbc: torch.Tensor) -> bool:
        """Inference in float32 or bfloat16 on the CPU where the C kernels are available (and the
        sizes fit them)."""
        kernel_inputs = xbc.device.type == "cpu" and xbc.dtype in (torch.float32, torch.bfloat16)
        if torch.is_grad_enabled() or not kernel_inputs:
            return False
        return cpu_kernels.ssd_fits(self.headdim, self.d_state) and cpu_kernels.available()

    def forward(self, hidden_states: torch.Tensor) -> torch.Tensor:
        """(batch, L, d_model) -> (batch, L, d_model)."""
        z, xbc, dt = torch.split(self.in_proj(hidden_states), [self.d_inner, self.conv_dim, self.nheads], -1)
        if self._uses_fused_scans(xbc):
            y, norm = self._fused_scans(xbc, dt), self.norm
            if not cpu_kernels.norm_fits(norm.group_size, self.d_inner):
                return self.out_proj(norm(y, z).to(hidden_states.dtype))
            autocast = torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16
            out_dtype = torch.bfloat16 if autocast else hidden_states.dtype  # what out_proj runs in
            y = cpu_kernels.gated_rms_norm(y, z, norm.weight, norm.eps, norm.group_size, out_dtype)
            return self.out_proj(y)
        y = self._direction(xbc, dt, "", reverse=False)
        if self.bidirectional:
            y = (y + self._direction(xbc, dt, "_b", reverse=True)) / 2
        return self.out_proj(self.norm(y, z).to(hidden_states.dtype))

    def allocate_inference_cache(
        self, batch: int, device: torch.device | None = None, dtype: torch.dtype | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (conv_state (batch, conv_dim, d_conv), ssm_state (batch, nheads, headdim, d_state))."""
        conv_state = torch.zeros(batch, self.conv_dim, self.d_conv, device=device, dtype=dtype)
        ssm_state = torch.zeros(
            batch, self.nheads, self.headdim, self.d_state, device=device, dtype=torch.float32
        )
        return conv_state, ssm_state

    def step(
        self, hidden_states: torch.Tensor, conv_state: torch.Tensor, ssm_state: torch.Tensor
    ) -> torch.Tensor:
        """One token (batch, 1, d_model) -> (batch, 1, d_model), updating the states in place.

        Only the unidirectional mixer has a token-by-token form.
        """
        if self.bidirectional:
            raise ValueError("step: a bidirectional Mamba2 sees the whole sequence; use forward()")
        projected = self.in_proj(hidden_states.squeeze(1))
        z, xbc, dt = torch.split(projected, [self.d_inner, self.conv_dim, self.nheads], dim=-1)
        conv_state.copy_(torch.roll(conv_state, shifts=-1, dims=-1))
        conv_state[:, :, -1] = xbc
        weight = rearrange(self.conv1d.weight, "d 1 w -> d w")
        x, B, C = self._split_xbc(self.act((conv_state * weight).sum(-1) + self.conv1d.bias).float())
        repeats = self.nheads // self.ngroups
        B = repeat(B, "b g n -> b (g r) n", r=repeats)
        C = repeat(C, "b g n -> b (g r) n", r=repeats)
        dt = F.softplus(dt.float() + self.dt_bias.float())  # (b, h)
        decay = torch.exp(dt * -torch.exp(self.A_log.float()))[..., None, None]
        ssm_state.copy_(decay * ssm_state + torch.einsum("bh,bhp,bhn->bhpn", dt, x, B))
        y = torch.einsum("bhpn,bhn->bhp", ssm_state, C) + self.D.float()[:, None] * x
        y = self.norm(rearrange(y, "b h p -> b (h p)"), z)
        return self.out_proj(y.to(hidden_states.dtype)).unsqueeze(1)
