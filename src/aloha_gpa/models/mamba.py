"""Mamba (Gu & Dao, 2023): the selective scan and the Mamba mixer block.

``selective_scan`` has ``mamba_ssm``'s signature and semantics (``selective_scan_ref``):

    delta = softplus(delta + delta_bias)        (when delta_softplus)
    h_t   = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t
    y_t   = C_t . h_t + D * u_t;   y *= silu(z)

computed in float32 (float64 inputs stay float64, for gradcheck). On CPU (and on CUDA without
``mamba_ssm``) the recurrence runs as a blocked sequential scan in a custom autograd Function:
states are kept only at block starts, and the backward pass recomputes each block and runs the
reverse recurrence, so memory is O(L / block) states and the backward is linear in L (autograd
through a per-step loop is quadratic). The scan works time-major with channels innermost, so the
per-step update is one in-place ``addcmul_`` on a contiguous (batch, d_state, d_inner) slice and
each block's decays and drives are built into one reused buffer; the mixer calls it on the
(batch, L, channels) tensors its projections produce (``selective_scan_channels_last``), with a
``reverse`` scan for the second direction, so no transposes or flips are copied.
``selective_scan_reference`` is the plain sequential oracle it is tested against. With
``mamba_ssm`` installed and its CUDA kernel present, CUDA tensors use the fused kernel; for
inference on the CPU (no autograd) the C kernel of ``models.cpu_kernels`` runs the recurrence
where it is available.

``Mamba`` keeps ``mamba_simple``'s parameter names and initialisation, so state dicts move
between this module and the fused implementation.
"""

from __future__ import annotations

import math
from functools import cache

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from torch import nn

from aloha_gpa.models import cpu_kernels

DEFAULT_BLOCK = 32
"""Steps per block of the CPU scan: one saved state per block."""


def _compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """float64 stays float64 (for gradcheck); everything else is computed in float32."""
    return torch.float64 if dtype == torch.float64 else torch.float32


def _prepare(
    u: torch.Tensor,
    delta: torch.Tensor,
    delta_bias: torch.Tensor | None,
    delta_softplus: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """u and delta in the compute dtype, delta with its bias and softplus; channels last."""
    compute = _compute_dtype(u.dtype)
    u, delta = u.to(compute), delta.to(compute)
    if delta_bias is not None:
        delta = delta + delta_bias.to(compute)
    if delta_softplus:
        delta = F.softplus(delta)
    return u, delta


def _finish(
    y: torch.Tensor, u: torch.Tensor, D: torch.Tensor | None, z: torch.Tensor | None, dtype: torch.dtype
) -> torch.Tensor:
    """y + D u, gated by silu(z), in ``dtype``; channels last."""
    if D is not None:
        y = torch.addcmul(y, u, D.to(u.dtype))
    if z is not None:
        y = y * F.silu(z.to(u.dtype))
    return y.to(dtype)


def selective_scan_reference(
    u: torch.Tensor,
    delta: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    D: torch.Tensor | None = None,
    z: torch.Tensor | None = None,
    delta_bias: torch.Tensor | None = None,
    delta_softplus: bool = True,
) -> torch.Tensor:
    """Plain sequential scan (the oracle). Shapes: u, delta, z (batch, d_inner, L); A
    (d_inner, d_state); B, C (batch, d_state, L); D, delta_bias (d_inner,). Runs in float64
    when given float64, float32 otherwise (as :func:`selective_scan`)."""
    dtype = u.dtype
    u, delta = _prepare(u.mT, delta.mT, delta_bias, delta_softplus)
    A, B, C = A.to(u.dtype), B.to(u.dtype), C.to(u.dtype)
    state = u.new_zeros(u.shape[0], u.shape[2], A.shape[1])
    outputs = []
    for t in range(u.shape[1]):
        decay = torch.exp(delta[:, t, :, None] * A)  # (b, d, n)
        drive = delta[:, t, :, None] * B[:, None, :, t] * u[:, t, :, None]
        state = decay * state + drive
        outputs.append(torch.einsum("bdn,bn->bd", state, C[:, :, t]))
    z = None if z is None else z.mT
    return _finish(torch.stack(outputs, dim=1), u, D, z, dtype).mT


def _block_terms(
    u: torch.Tensor, delta: torch.Tensor, A_t: torch.Tensor, B: torch.Tensor, s: slice, buffers: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """exp(delta A) and delta B u for the steps ``s`` of time-major u, delta (L, b, d), B (L, b, n)
    and A_t (n, d), written into ``buffers`` (2, block, b, n, d): two contiguous (k, b, n, d)
    tensors, channels innermost so every elementwise op runs along d. Reusing one buffer for
    every block keeps it in cache and avoids a fresh allocation's page faults per block."""
    d = delta[s, :, None, :]
    decay, drive = buffers[0, : d.shape[0]], buffers[1, : d.shape[0]]
    torch.mul(d, A_t, out=decay).exp_()
    torch.mul(d * u[s, :, None, :], B[s, :, :, None], out=drive)
    return decay, drive


def _blocks(length: int, block: int, reverse: bool) -> list[slice]:
    """The blocks of a scan in the order it visits them."""
    blocks = [slice(begin, min(begin + block, length)) for begin in range(0, length, block)]
    return blocks[::-1] if reverse else blocks


def _run_block(start: torch.Tensor, decay: torch.Tensor, drive: torch.Tensor, reverse: bool) -> torch.Tensor:
    """h_t = decay_t * h_prev + drive_t over one block, in place: ``drive`` becomes the states."""
    length = decay.shape[0]
    previous = start
    for t in range(length - 1, -1, -1) if reverse else range(length):
        previous = drive[t].addcmul_(decay[t], previous)
    return drive


class _BlockedScan(torch.autograd.Function):
    """y_t = C_t . h_t for h_t = exp(delta_t A) h_prev + delta_t B_t u_t, block by block, where
    h_prev is h_{t-1}, or h_{t+1} for a ``reverse`` scan (the flipped sequence's scan, unflipped).

    Works time-major (u, delta (L, b, d); B, C (L, b, n); states (b, n, d)) so that the per-step
    update is one in-place ``addcmul_`` on a contiguous slice: no copies and no strided access
    in the only part that cannot be vectorised over time.
    """

    @staticmethod
    def forward(ctx, u, delta, A, B, C, block: int, reverse: bool):
        length, batch, channels = u.shape
        A_t = A.t().contiguous()
        starts = []
        state = u.new_zeros(batch, A.shape[1], channels)
        y = u.new_empty(length, batch, channels)
        buffers = u.new_empty(2, min(block, length), *state.shape)
        for s in _blocks(length, block, reverse):
            starts.append(state)
            states = _run_block(state, *_block_terms(u, delta, A_t, B, s, buffers), reverse)
            state = states[0 if reverse else -1].clone()
            y[s] = torch.matmul(C[s, :, None, :], states).squeeze(2)
        ctx.save_for_backward(u, delta, A_t, B, C, torch.stack(starts))
        ctx.block, ctx.reverse = block, reverse
        return y

    @staticmethod
    def backward(ctx, grad_y):
        u, delta, A_t, B, C, starts = ctx.saved_tensors
        reverse = ctx.reverse
        grad_y = grad_y.to(u.dtype).contiguous()
        du, ddelta = torch.empty_like(u), torch.empty_like(delta)
        dA_t, dB, dC = torch.zeros_like(A_t), torch.empty_like(B), torch.empty_like(C)
        carry = torch.zeros_like(starts[0])  # decay_next * dL/dh_next, flowing against the scan
        buffers = u.new_empty(2, min(ctx.block, u.shape[0]), *carry.shape)
        blocks = _blocks(u.shape[0], ctx.block, reverse)
        for index in reversed(range(len(blocks))):
            s, start = blocks[index], starts[index][None]
            decay, drive = _block_terms(u, delta, A_t, B, s, buffers)
            states = _run_block(starts[index], decay, drive, reverse)
            previous = torch.cat([states[1:], start]) if reverse else torch.cat([start, states[:-1]])
            dC[s] = torch.matmul(states, grad_y[s, :, :, None]).squeeze(-1)
            # dL/dh_t = C_t g_t + decay_next dL/dh_next, accumulated in place against the scan.
            grad_state = torch.mul(grad_y[s, :, None, :], C[s, :, :, None], out=torch.empty_like(states))
            last = grad_state.shape[0] - 1
            grad_state[0 if reverse else last] += carry
            for t in range(1, last + 1) if reverse else range(last - 1, -1, -1):
                following = t - 1 if reverse else t + 1
                grad_state[t].addcmul_(decay[following], grad_state[following])
            carry = decay[last] * grad_state[last] if reverse else decay[0] * grad_state[0]
            grad_decay = grad_state * previous * decay  # d/d(delta*A) of exp(delta*A)
            d = delta[s]
            # Elementwise products and reductions: einsum would batch these over d and copy
            # every (k b, n) slice separately.
            ddelta[s] = (grad_decay * A_t).sum(2)
            dA_t += (grad_decay * d[:, :, None, :]).sum((0, 1))
            grad_drive_b = torch.matmul(B[s, :, None, :], grad_state).squeeze(2)  # sum over n of g * B
            ddelta[s] += grad_drive_b * u[s]
            du[s] = grad_drive_b * d
            dB[s] = torch.matmul(grad_state, (d * u[s])[..., None]).squeeze(-1)
        return du, ddelta, dA_t.t(), dB, dC, None, None


def depthwise_conv(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, *, reverse: bool = False
) -> torch.Tensor:
    """``Conv1d(groups=channels, padding=width - 1)[..., :L]`` (Mamba's causal conv) on
    channels-last x (batch, L, channels), as ``width`` shifted multiply-adds along L; ``reverse``
    is the flipped sequence's causal conv, unflipped (an anti-causal conv). ``weight`` is the
    Conv1d's (channels, 1, width). Returns (batch, L, channels) in float32 at least."""
    width, length = weight.shape[-1], x.shape[1]
    x = x.to(torch.promote_types(x.dtype, torch.float32))  # once: mixed-dtype taps convert per tap
    taps = rearrange(weight, "c 1 w -> w c").to(x.dtype)
    # Tap width-1 reads x_t itself; tap j reads x_{t -+ shift}, shift = width-1-j, which is zero
    # for the first ``shift`` outputs (causal) or the last ``shift`` (reverse): no padded copy.
    out = x * taps[width - 1]
    for j in range(width - 1):
        shift = width - 1 - j
        if shift >= length:
            continue
        if reverse:
            out[:, : length - shift].addcmul_(x[:, shift:], taps[j])
        else:
            out[:, shift:].addcmul_(x[:, : length - shift], taps[j])
    return out if bias is None else out.add_(bias)


@cache
def _cuda_selective_scan():
    """mamba_ssm's fused selective scan when installed with its CUDA kernel, else None."""
    try:
        from mamba_ssm.ops import selective_scan_interface as interface
    except Exception:  # not installed, or built without a working CUDA extension
        return None
    if getattr(interface, "selective_scan_cuda", None) is None:
        return None
    return interface.selective_scan_fn


def _check_scan_shapes(
    u: torch.Tensor,
    delta: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    *,
    channels_last: bool,
) -> None:
    if u.dim() != 3 or delta.shape != u.shape or A.dim() != 2 or B.dim() != 3 or C.shape != B.shape:
        inner, state = ("L, d_inner", "L, d_state") if channels_last else ("d_inner, L", "d_state, L")
        raise ValueError(
            f"selective_scan: expected u, delta (batch, {inner}), A (d_inner, d_state), "
            f"B, C (batch, {state}); got u {tuple(u.shape)}, delta {tuple(delta.shape)}, "
            f"A {tuple(A.shape)}, B {tuple(B.shape)}, C {tuple(C.shape)}"
        )


def selective_scan(
    u: torch.Tensor,
    delta: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    D: torch.Tensor | None = None,
    z: torch.Tensor | None = None,
    delta_bias: torch.Tensor | None = None,
    delta_softplus: bool = True,
    *,
    block: int = DEFAULT_BLOCK,
) -> torch.Tensor:
    """Selective scan with ``mamba_ssm``'s shapes, returning (batch, d_inner, L) in u's dtype."""
    _check_scan_shapes(u, delta, A, B, C, channels_last=False)
    fused = _cuda_selective_scan() if u.is_cuda else None
    if fused is not None:
        return fused(u, delta.to(u.dtype), A, B, C, D, z, delta_bias, delta_softplus)
    z = None if z is None else z.mT
    return selective_scan_channels_last(
        u.mT, delta.mT, A, B.mT, C.mT, D, z, delta_bias, delta_softplus, block=block
    ).mT


@torch.compiler.disable  # compiled, inductor unrolls the per-step loop: slower than this kernel
def selective_scan_channels_last(
    u: torch.Tensor,
    delta: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    D: torch.Tensor | None = None,
    z: torch.Tensor | None = None,
    delta_bias: torch.Tensor | None = None,
    delta_softplus: bool = True,
    *,
    reverse: bool = False,
    block: int = DEFAULT_BLOCK,
) -> torch.Tensor:
    """:func:`selective_scan` on (batch, L, channels) tensors (u, delta, z (b, L, d_inner); B, C
    (b, L, d_state)), the layout a ``Linear`` produces, so the mixer needs no transposes;
    ``reverse`` scans from the last step to the first (equal to flipping the inputs along L,
    scanning, and flipping the output back, without the copies). Returns (b, L, d_inner).
    Without autograd, on the CPU, the C kernel of ``models.cpu_kernels`` runs the recurrence
    where it is available."""
    _check_scan_shapes(u, delta, A, B, C, channels_last=True)
    if block < 1:
        raise ValueError(f"block: expected >= 1, got {block}")
    fused = _cuda_selective_scan() if u.is_cuda else None
    if fused is not None:  # mamba_ssm's kernel takes (b, d, L) and scans forwards only
        flip = (lambda t: t.flip(1)) if reverse else (lambda t: t)
        z = None if z is None else flip(z).mT
        y = fused(
            flip(u).mT,
            flip(delta).mT.to(u.dtype),
            A,
            flip(B).mT,
            flip(C).mT,
            D,
            z,
            delta_bias,
            delta_softplus,
        )
        return flip(y.mT)
    dtype = u.dtype
    with torch.autocast(device_type=u.device.type, enabled=False):
        u, delta = _prepare(u, delta, delta_bias, delta_softplus)
        B, C = B.to(u.dtype), C.to(u.dtype)
        differentiable = torch.is_grad_enabled() and any(t.requires_grad for t in (u, delta, A, B, C))
        if not differentiable and cpu_kernels.supports_selective(u, B) and cpu_kernels.available():
            return _finish(cpu_kernels.selective_scan(u, delta, A, B, C, reverse), u, D, z, dtype)
        # Time-major and contiguous (free for batch 1): batched matmuls over (k, b) on strided
        # operands copy every matrix separately.
        u_t, delta_t, B_t, C_t = (t.transpose(0, 1).contiguous() for t in (u, delta, B, C))
        y = _BlockedScan.apply(u_t, delta_t, A.to(u.dtype), B_t, C_t, block, reverse)
        return _finish(y.transpose(0, 1), u, D, z, dtype)


class Mamba(nn.Module):
    """The Mamba mixer (``mamba_simple.Mamba``): (batch, L, d_model) -> (batch, L, d_model).

    Args:
        d_model: token width.
        d_state: SSM state size N per channel.
        d_conv: width of the causal depthwise convolution.
        expand: d_inner = expand * d_model.
        bidirectional: also scan the reversed sequence with its own conv / x_proj / dt_proj /
            A / D (Vision Mamba v2) and average the two; for tokens without a causal order.
        block: steps per block of the CPU scan.
    """

    def __init__(
        self,
        d_model: int,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        *,
        bidirectional: bool = False,
        dt_min: float = 0.001,
        dt_max: float = 0.1,
        dt_init_floor: float = 1e-4,
        block: int = DEFAULT_BLOCK,
    ) -> None:
        super().__init__()
        self.d_model, self.d_state, self.d_conv = d_model, d_state, d_conv
        self.d_inner = expand * d_model
        self.dt_rank = math.ceil(d_model / 16)
        self.bidirectional, self.block = bidirectional, block
        self.in_proj = nn.Linear(d_model, 2 * self.d_inner, bias=False)
        self.out_proj = nn.Linear(self.d_inner, d_model, bias=False)
        self.act = nn.SiLU()
        suffixes = ("", "_b") if bidirectional else ("",)
        for suffix in suffixes:
            conv = nn.Conv1d(self.d_inner, self.d_inner, d_conv, groups=self.d_inner, padding=d_conv - 1)
            dt_proj = nn.Linear(self.dt_rank, self.d_inner, bias=True)
            self._init_dt_proj(dt_proj, dt_min, dt_max, dt_init_floor)
            A = repeat(torch.arange(1, d_state + 1, dtype=torch.float32), "n -> d n", d=self.d_inner)
            A_log = nn.Parameter(torch.log(A))
            A_log._no_weight_decay = True
            D = nn.Parameter(torch.ones(self.d_inner))
            D._no_weight_decay = True
            setattr(self, f"conv1d{suffix}", conv)
            setattr(self, f"x_proj{suffix}", nn.Linear(self.d_inner, self.dt_rank + 2 * d_state, bias=False))
            setattr(self, f"dt_proj{suffix}", dt_proj)
            # mamba_simple names the reverse direction's parameters A_b_log and D_b.
            setattr(self, "A_log" if not suffix else "A_b_log", A_log)
            setattr(self, f"D{suffix}", D)

    def _init_dt_proj(self, dt_proj: nn.Linear, dt_min: float, dt_max: float, floor: float) -> None:
        """mamba_simple's init: weight U(+-dt_rank^-0.5); bias = softplus^-1 of a log-uniform dt."""
        bound = self.dt_rank**-0.5
        nn.init.uniform_(dt_proj.weight, -bound, bound)
        dt = torch.exp(torch.rand(self.d_inner) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
        dt = dt.clamp(min=floor)
        with torch.no_grad():
            dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))
        dt_proj.bias._no_reinit = True

    def _direction(self, x: torch.Tensor, z: torch.Tensor, suffix: str, reverse: bool) -> torch.Tensor:
        """One scan direction over channels-last x, z (batch, L, d_inner) -> (batch, L, d_inner);
        ``reverse`` is the flipped sequence's direction, computed without flipping."""
        conv = getattr(self, f"conv1d{suffix}")
        x = self.act(depthwise_conv(x, conv.weight, conv.bias, reverse=reverse))
        dt, B, C = torch.split(
            getattr(self, f"x_proj{suffix}")(x), [self.dt_rank, self.d_state, self.d_state], -1
        )
        dt_proj = getattr(self, f"dt_proj{suffix}")
        dt = F.linear(dt, dt_proj.weight)
        A = -torch.exp(getattr(self, "A_log" if not suffix else "A_b_log").float())
        D = getattr(self, f"D{suffix}").float()
        bias = dt_proj.bias.float()
        return selective_scan_channels_last(
            x, dt, A, B, C, D, z, bias, True, reverse=reverse, block=self.block
        )

    def _suffixes(self) -> tuple[str, ...]:
        return ("", "_b") if self.bidirectional else ("",)

    def _kernel_parameters(self) -> tuple[torch.Tensor, ...]:
        """Both directions' conv taps, conv biases, A transposed (dirs, d_state, d_inner), D and dt
        biases, stacked for the C kernels (:func:`cpu_kernels.direction_parameters`)."""
        return cpu_kernels.direction_parameters(
            self,
            [getattr(self, f"conv1d{suffix}") for suffix in self._suffixes()],
            [self.A_log, self.A_b_log] if self.bidirectional else [self.A_log],
            [getattr(self, f"D{suffix}") for suffix in self._suffixes()],
            [getattr(self, f"dt_proj{suffix}").bias for suffix in self._suffixes()],
            A_pattern="r d n -> r n d",
        )

    def _uses_fused_scans(self, x: torch.Tensor) -> bool:
        """Inference in float32 or bfloat16 on the CPU where the C kernels are available and fit."""
        kernel_inputs = x.device.type == "cpu" and x.dtype in (torch.float32, torch.bfloat16)
        if torch.is_grad_enabled() or not kernel_inputs:
            return False
        return cpu_kernels.mamba1_fits(self.d_inner, self.d_state) and cpu_kernels.available()

    @torch.compiler.disable  # the C kernels: compiled inference calls them eagerly
    def _fused_scans(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Both directions in two C kernels around the x / dt projections (inference on the CPU):
        convs + SiLU, then scans with the softplus, D skip, direction mean and gate (b, L, d_inner)."""
        taps, bias, A_t, D, dt_bias = self._kernel_parameters()
        convolved = cpu_kernels.mamba1_conv(x, taps, bias)
        deltas, bcs = [], []
        for index, suffix in enumerate(self._suffixes()):
            projected = getattr(self, f"x_proj{suffix}")(convolved[index])
            deltas.append(F.linear(projected[..., : self.dt_rank], getattr(self, f"dt_proj{suffix}").weight))
            bcs.append(projected)
        bc = torch.stack(bcs)
        return cpu_kernels.mamba1_scans(convolved, torch.stack(deltas), dt_bias, A_t, bc, self.dt_rank, D, z)

    def forward(self, hidden_states: torch.Tensor) -> torch.Tensor:
        """(batch, L, d_model) -> (batch, L, d_model)."""
        x, z = self.in_proj(hidden_states).chunk(2, dim=-1)
        if self._uses_fused_scans(x):
            return self.out_proj(self._fused_scans(x, z).to(hidden_states.dtype))
        y = self._direction(x, z, "", reverse=False)
        if self.bidirectional:
            y = (y + self._direction(x, z, "_b", reverse=True).to(y.dtype)) / 2
        return self.out_proj(y.to(hidden_states.dtype))

    def allocate_inference_cache(
        self, batch: int, device: torch.device | None = None, dtype: torch.dtype | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (conv_state (batch, d_inner, d_conv), ssm_state (batch, d_inner, d_state))."""
        conv_state = torch.zeros(batch, self.d_inner, self.d_conv, device=device, dtype=dtype)
        ssm_state = torch.zeros(batch, self.d_inner, self.d_state, device=device, dtype=torch.float32)
        return conv_state, ssm_state

    def step(
        self, hidden_states: torch.Tensor, conv_state: torch.Tensor, ssm_state: torch.Tensor
    ) -> torch.Tensor:
        """One token (batch, 1, d_model) -> (batch, 1, d_model), updating the states in place.

        Only the unidirectional mixer has a token-by-token form.
        """
        if self.bidirectional:
            raise ValueError("step: a bidirectional Mamba sees the whole sequence; use forward()")
        xz = self.in_proj(hidden_states.squeeze(1))  # (b, 2 * d_inner)
        x, z = xz.chunk(2, dim=-1)
        conv_state.copy_(torch.roll(conv_state, shifts=-1, dims=-1))
        conv_state[:, :, -1] = x
        weight = rearrange(self.conv1d.weight, "d 1 w -> d w")
        x = self.act((conv_state * weight).sum(-1) + self.conv1d.bias).float()
        dt, B, C = torch.split(
            self.x_proj(x.to(xz.dtype)).float(), [self.dt_rank, self.d_state, self.d_state], dim=-1
        )
        dt = F.softplus(F.linear(dt, self.dt_proj.weight.float()) + self.dt_proj.bias.float())
        A = -torch.exp(self.A_log.float())
        decay = torch.exp(dt[..., None] * A)  # (b, d, n)
        ssm_state.copy_(ssm_state * decay + (dt * x)[..., None] * B[:, None, :])
        y = torch.einsum("bdn,bn->bd", ssm_state, C) + self.D.float() * x
        y = y * F.silu(z.float())
        return self.out_proj(y.to(hidden_states.dtype)).unsqueeze(1)
