"""Mamba (Gu & Dao, 2023): the selective scan and the Mamba mixer block.

``selective_scan`` has ``mamba_ssm``'s signature and semantics (``selective_scan_ref``):

    delta = softplus(delta + delta_bias)        (when delta_softplus)
    h_t   = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t
    y_t   = C_t . h_t + D * u_t;   y *= silu(z)

computed in float32 (float64 inputs stay float64, for gradcheck). On CPU (and on CUDA without
``mamba_ssm``) the recurrence runs as a blocked sequential scan in a custom autograd Function:
states are kept only at block starts, and the backward pass recomputes each block and runs the
reverse recurrence, so memory is O(L / block) states and the backward is linear in L (autograd
through a per-step loop is quadratic). ``selective_scan_reference`` is the plain sequential
oracle it is tested against. With ``mamba_ssm`` installed and its CUDA kernel present, CUDA
tensors use the fused kernel.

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
    compute = _compute_dtype(u.dtype)
    u, delta = u.to(compute), delta.to(compute)
    if delta_bias is not None:
        delta = delta + delta_bias.to(compute)[None, :, None]
    if delta_softplus:
        delta = F.softplus(delta)
    return u, delta


def _finish(
    y: torch.Tensor, u: torch.Tensor, D: torch.Tensor | None, z: torch.Tensor | None, dtype: torch.dtype
) -> torch.Tensor:
    if D is not None:
        y = y + u * D.to(u.dtype)[None, :, None]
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
    u, delta = _prepare(u, delta, delta_bias, delta_softplus)
    A, B, C = A.to(u.dtype), B.to(u.dtype), C.to(u.dtype)
    state = u.new_zeros(u.shape[0], u.shape[1], A.shape[1])
    outputs = []
    for t in range(u.shape[-1]):
        decay = torch.exp(delta[:, :, t, None] * A)  # (b, d, n)
        drive = delta[:, :, t, None] * B[:, None, :, t] * u[:, :, t, None]
        state = decay * state + drive
        outputs.append(torch.einsum("bdn,bn->bd", state, C[:, :, t]))
    return _finish(torch.stack(outputs, dim=-1), u, D, z, dtype)


def _block_states(
    start: torch.Tensor, decay: torch.Tensor, drive: torch.Tensor, out: torch.Tensor
) -> torch.Tensor:
    """Run h_t = decay_t * h_{t-1} + drive_t over one block into ``out`` (b, d, k, n)."""
    state = start
    for t in range(decay.shape[2]):
        state = torch.addcmul(drive[:, :, t], decay[:, :, t], state)
        out[:, :, t] = state
    return state


def _block_terms(
    u: torch.Tensor, delta: torch.Tensor, A: torch.Tensor, B: torch.Tensor, s: slice
) -> tuple[torch.Tensor, torch.Tensor]:
    """exp(delta A) and delta B u for the steps ``s``: two (b, d, k, n) tensors."""
    d = delta[:, :, s]
    decay = torch.exp(d[..., None] * A[None, :, None, :])
    drive = (d * u[:, :, s])[..., None] * rearrange(B[:, :, s], "b n k -> b 1 k n")
    return decay, drive


class _BlockedScan(torch.autograd.Function):
    """y_t = C_t . h_t for h_t = exp(delta_t A) h_{t-1} + delta_t B_t u_t, block by block."""

    @staticmethod
    def forward(ctx, u, delta, A, B, C, block: int):
        batch, channels, length = u.shape
        starts = []
        state = u.new_zeros(batch, channels, A.shape[1])
        y = u.new_empty(batch, channels, length)
        buffer = u.new_empty(batch, channels, min(block, length), A.shape[1])
        for begin in range(0, length, block):
            s = slice(begin, min(begin + block, length))
            starts.append(state)
            decay, drive = _block_terms(u, delta, A, B, s)
            states = buffer[:, :, : s.stop - s.start]
            state = _block_states(state, decay, drive, states)
            y[:, :, s] = torch.einsum("bdkn,bnk->bdk", states, C[:, :, s])
        ctx.save_for_backward(u, delta, A, B, C, torch.stack(starts))
        ctx.block = block
        return y

    @staticmethod
    def backward(ctx, grad_y):
        u, delta, A, B, C, starts = ctx.saved_tensors
        block, length = ctx.block, u.shape[-1]
        grad_y = grad_y.to(u.dtype)
        du, ddelta = torch.zeros_like(u), torch.zeros_like(delta)
        dA, dB, dC = torch.zeros_like(A), torch.zeros_like(B), torch.zeros_like(C)
        carry = torch.zeros_like(starts[0])  # decay_{t+1} * dL/dh_{t+1}, flowing backwards
        begins = list(range(0, length, block))
        buffer = u.new_empty(u.shape[0], u.shape[1], min(block, length), A.shape[1])
        for index in reversed(range(len(begins))):
            s = slice(begins[index], min(begins[index] + block, length))
            decay, drive = _block_terms(u, delta, A, B, s)
            states = buffer[:, :, : s.stop - s.start]
            _block_states(starts[index], decay, drive, states)
            previous = torch.cat([starts[index][:, :, None], states[:, :, :-1]], dim=2)
            dC[:, :, s] = torch.einsum("bdkn,bdk->bnk", states, grad_y[:, :, s])
            direct = grad_y[:, :, s, None] * rearrange(C[:, :, s], "b n k -> b 1 k n")
            grad_state = torch.empty_like(states)
            for t in reversed(range(states.shape[2])):
                total = direct[:, :, t] + carry
                grad_state[:, :, t] = total
                carry = decay[:, :, t] * total
            grad_decay = grad_state * previous * decay  # d/d(delta*A) of exp(delta*A)
            d = delta[:, :, s]
            ddelta[:, :, s] = torch.einsum("bdkn,dn->bdk", grad_decay, A)
            dA += torch.einsum("bdkn,bdk->dn", grad_decay, d)
            grad_drive_b = torch.einsum("bdkn,bnk->bdk", grad_state, B[:, :, s])  # sum over n of g * B
            ddelta[:, :, s] += grad_drive_b * u[:, :, s]
            du[:, :, s] = grad_drive_b * d
            dB[:, :, s] = torch.einsum("bdkn,bdk->bnk", grad_state, d * u[:, :, s])
        return du, ddelta, dA, dB, dC, None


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
    if u.dim() != 3 or delta.shape != u.shape or A.dim() != 2 or B.dim() != 3 or C.shape != B.shape:
        raise ValueError(
            "selective_scan: expected u, delta (batch, d_inner, L), A (d_inner, d_state), "
            f"B, C (batch, d_state, L); got u {tuple(u.shape)}, delta {tuple(delta.shape)}, "
            f"A {tuple(A.shape)}, B {tuple(B.shape)}, C {tuple(C.shape)}"
        )
    if block < 1:
        raise ValueError(f"block: expected >= 1, got {block}")
    fused = _cuda_selective_scan() if u.is_cuda else None
    if fused is not None:
        return fused(u, delta.to(u.dtype), A, B, C, D, z, delta_bias, delta_softplus)
    dtype = u.dtype
    with torch.autocast(device_type=u.device.type, enabled=False):
        u, delta = _prepare(u, delta, delta_bias, delta_softplus)
        y = _BlockedScan.apply(u, delta, A.to(u.dtype), B.to(u.dtype), C.to(u.dtype), block)
        return _finish(y, u, D, z, dtype)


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

    def _direction(self, x: torch.Tensor, z: torch.Tensor, suffix: str) -> torch.Tensor:
        """One scan direction: x, z (batch, d_inner, L) -> (batch, d_inner, L)."""
        length = x.shape[-1]
        conv = getattr(self, f"conv1d{suffix}")
        x = self.act(conv(x)[..., :length])
        x_dbl = getattr(self, f"x_proj{suffix}")(rearrange(x, "b d l -> (b l) d").contiguous())
        dt, B, C = torch.split(x_dbl, [self.dt_rank, self.d_state, self.d_state], dim=-1)
        dt_proj = getattr(self, f"dt_proj{suffix}")
        dt = rearrange(dt_proj.weight @ dt.t(), "d (b l) -> b d l", l=length)
        B = rearrange(B, "(b l) n -> b n l", l=length)
        C = rearrange(C, "(b l) n -> b n l", l=length)
        A = -torch.exp(getattr(self, "A_log" if not suffix else "A_b_log").float())
        D = getattr(self, f"D{suffix}")
        return selective_scan(x, dt, A, B, C, D.float(), z, dt_proj.bias.float(), True, block=self.block)

    def forward(self, hidden_states: torch.Tensor) -> torch.Tensor:
        """(batch, L, d_model) -> (batch, L, d_model)."""
        xz = rearrange(self.in_proj(hidden_states), "b l d -> b d l")
        x, z = xz.chunk(2, dim=1)
        y = self._direction(x, z, "")
        if self.bidirectional:
            y_b = self._direction(x.flip(-1), z.flip(-1), "_b").flip(-1)
            y = (y + y_b.to(y.dtype)) / 2
        y = rearrange(y, "b d l -> b l d").to(hidden_states.dtype).contiguous()  # see act.attend
        return self.out_proj(y)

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
