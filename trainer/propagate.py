"""Fast path of trainer/model.py: T rounds of message, sum and GRU as one autograd Function.

Same function as the step-by-step loop of ``GatedGNN`` (same parameters), computed in
another order that does fewer, larger operations on CPU:

* the message transform is folded into the GRU input projection, since
  ``W_ih (A (W_m h + b_m)) + b_ih = (W_ih W_m) (A h) + deg (W_ih b_m) + b_ih``;
* states are kept feature-major ([H, B*n]) so every gate is a contiguous block;
* one operand ``Z = [A h; deg; 1; h]`` feeds three GEMMs per step
  (r and z gates, input part of n, hidden part of n) with the biases folded in;
* step 0 uses only the nonzero rows of ``h(0)`` (its input features);
* the backward pass is written by hand: about 10 elementwise ops per step instead of ~40;
* with ``low_precision`` the GEMMs take bfloat16 operands (AMX on this CPU) and accumulate
  into the float32 state; everything else (gates, state, gradients' sums) stays float32.

Results agree with the loop to float rounding (tests/trainer/test_trainer_model.py).
"""

from __future__ import annotations

from typing import Any

import torch


def _aggregate_fm(x: torch.Tensor, adj_t: torch.Tensor, out: torch.Tensor) -> None:
    """Feature-major neighbour sum: ``out[:, (b, i)] = sum_j adj_t[b, j, i] x[:, (b, j)]``."""
    hs = x.shape[0]
    bsz, n, _ = adj_t.shape
    res = torch.bmm(x.view(hs, bsz, n).transpose(0, 1), adj_t)
    out.view(hs, bsz, n).copy_(res.transpose(0, 1))


def _mm(
    a: torch.Tensor, b: torch.Tensor, low: bool, out: torch.Tensor | None = None
) -> torch.Tensor:
    """``a @ b`` in float32, from bfloat16 operands when ``low`` (the result is float32)."""
    if not low:
        return torch.mm(a, b, out=out) if out is not None else torch.mm(a, b)
    res = torch.mm(a.to(torch.bfloat16), b.to(torch.bfloat16))
    if out is not None:
        return out.copy_(res)
    return res.float()


def _rows0(hs: int, k0: int, device: torch.device) -> torch.Tensor:
    """Rows of Z that can be nonzero at step 0: A x0 (k0 rows), deg, 1, x0 (k0 rows)."""
    rows = list(range(k0)) + [hs, hs + 1] + list(range(hs + 2, hs + 2 + k0))
    return torch.tensor(rows, device=device)


class GatedPropagation(torch.autograd.Function):
    """h(T) [B, n, H] from adjacency [B, n, n], input features [B, n, k0] and folded weights.

    ``w_rz`` [2H, 2H+2] = [W_c | c | b_ih + b_hh | W_hh] (r, z rows);
    ``w_gin`` [H, H+2] = [W_c | c | b_ih] (n rows); ``w_ghn`` [H, H+1] = [b_hh | W_hh] (n rows).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        adj: torch.Tensor,
        feats: torch.Tensor,
        w_rz: torch.Tensor,
        w_gin: torch.Tensor,
        w_ghn: torch.Tensor,
        steps: int,
        low: bool = False,
    ) -> torch.Tensor:
        bsz, n, k0 = feats.shape
        hs, m = w_ghn.shape[0], bsz * n
        adj_t = adj.transpose(1, 2)
        z = feats.new_empty(steps + 1, 2 * hs + 2, m)  # Z_t = [A x_t; deg; 1; x_t]
        z[:, hs] = adj.sum(-1).reshape(1, m)
        z[:, hs + 1] = 1.0
        rz = feats.new_empty(steps, 2 * hs, m)
        nn_ = feats.new_empty(steps, hs, m)
        ghn = feats.new_empty(steps, hs, m)
        diff = feats.new_empty(steps, hs, m)
        gin = feats.new_empty(hs, m)
        z[0, hs + 2 :].zero_()
        z[0, hs + 2 : hs + 2 + k0] = feats.reshape(m, k0).t()
        _aggregate_fm(z[0, hs + 2 : hs + 2 + k0], adj_t, z[0, :k0])
        idx0 = _rows0(hs, k0, feats.device)
        z0 = z[0].index_select(0, idx0)
        for t in range(steps):
            if t == 0:
                torch.mm(w_rz.index_select(1, idx0), z0, out=rz[0])
                torch.mm(w_gin.index_select(1, idx0[: k0 + 2]), z0[: k0 + 2], out=gin)
                torch.mm(w_ghn[:, : k0 + 1], z0[k0 + 1 :], out=ghn[0])
            else:
                zt = z[t].to(torch.bfloat16) if low else z[t]
                _mm(w_rz, zt, low, out=rz[t])
                _mm(w_gin, zt[: hs + 2], low, out=gin)
                _mm(w_ghn, zt[hs + 1 :], low, out=ghn[t])
            rz[t].sigmoid_()
            r, u = rz[t, :hs], rz[t, hs:]
            nt = torch.addcmul(gin, r, ghn[t], out=nn_[t]).tanh_()
            torch.sub(z[t, hs + 2 :], nt, out=diff[t])
            torch.addcmul(nt, u, diff[t], out=z[t + 1, hs + 2 :])  # h' = n + z (h - n)
            if t + 1 < steps:
                _aggregate_fm(z[t + 1, hs + 2 :], adj_t, z[t + 1, :hs])
        ctx.save_for_backward(adj, z, rz, nn_, ghn, diff, w_rz, w_gin, w_ghn)
        ctx.steps, ctx.k0, ctx.low = steps, k0, low
        return z[steps, hs + 2 :].t().reshape(bsz, n, hs)

    @staticmethod
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[Any, ...]:  # type: ignore[override]
        adj, z, rz, nn_, ghn, diff, w_rz, w_gin, w_ghn = ctx.saved_tensors
        steps, k0, low = ctx.steps, ctx.k0, ctx.low
        bsz, n, hs = grad_out.shape
        m = bsz * n
        wc_t = torch.cat([w_gin[:, :hs], w_rz[:, :hs]]).t()  # [H, 3H], gate rows (n, r, z)
        whh_t = torch.cat([w_rz[:, hs + 2 :], w_ghn[:, 1:]]).t()  # [H, 3H], gate rows (r, z, n)
        d = grad_out.new_empty(4 * hs, m)  # rows: d gi_n, d r, d z (pre-activation), d gh_n
        dw_rz, dw_gin, dw_ghn = (torch.zeros_like(w) for w in (w_rz, w_gin, w_ghn))
        back = grad_out.new_empty(hs, m)
        dx = grad_out.reshape(m, hs).t().contiguous()
        for t in reversed(range(steps)):
            r, u = rz[t, :hs], rz[t, hs:]
            dxu = dx * u
            dn = dx - dxu
            torch.mul(dx, diff[t], out=d[2 * hs : 3 * hs])
            dnp = torch.addcmul(dn, dn, nn_[t] * nn_[t], value=-1.0, out=d[:hs])
            torch.mul(dnp, r, out=d[3 * hs :])
            torch.mul(dnp, ghn[t], out=d[hs : 2 * hs])
            d[hs : 3 * hs].mul_(torch.addcmul(rz[t], rz[t], rz[t], value=-1.0))
            if t == 0:
                idx0 = _rows0(hs, k0, grad_out.device)
                z0 = z[0].index_select(0, idx0)
                dw_rz.index_add_(1, idx0, d[hs : 3 * hs].mm(z0.t()))
                dw_gin.index_add_(1, idx0[: k0 + 2], d[:hs].mm(z0[: k0 + 2].t()))
                dw_ghn[:, : k0 + 1].add_(d[3 * hs :].mm(z0[k0 + 1 :].t()))
                break
            if low:
                zt, dl = z[t].to(torch.bfloat16), d.to(torch.bfloat16)
                dw_rz.add_(_mm(dl[hs : 3 * hs], zt.t(), low))
                dw_gin.add_(_mm(dl[:hs], zt[: hs + 2].t(), low))
                dw_ghn.add_(_mm(dl[3 * hs :], zt[hs + 1 :].t(), low))
                dx = dxu.add_(_mm(whh_t, dl[hs:], low))
                _aggregate_fm(_mm(wc_t, dl[: 3 * hs], low), adj, back)
            else:
                dw_rz.addmm_(d[hs : 3 * hs], z[t].t())
                dw_gin.addmm_(d[:hs], z[t, : hs + 2].t())
                dw_ghn.addmm_(d[3 * hs :], z[t, hs + 1 :].t())
                dx = torch.addmm(dxu, whh_t, d[hs:])
                _aggregate_fm(torch.mm(wc_t, d[: 3 * hs]), adj, back)
            dx.add_(back)
        return None, None, dw_rz, dw_gin, dw_ghn, None, None


def fold_weights(
    w_m: torch.Tensor,
    b_m: torch.Tensor,
    w_ih: torch.Tensor,
    w_hh: torch.Tensor,
    b_ih: torch.Tensor,
    b_hh: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(w_rz, w_gin, w_ghn) of `GatedPropagation` from the message and GRU parameters."""
    hs = w_m.shape[0]
    w_c = w_ih @ w_m
    c = (w_ih @ b_m)[:, None]
    w_rz = torch.cat([w_c[: 2 * hs], c[: 2 * hs], (b_ih + b_hh)[: 2 * hs, None], w_hh[: 2 * hs]], 1)
    w_gin = torch.cat([w_c[2 * hs :], c[2 * hs :], b_ih[2 * hs :, None]], 1)
    w_ghn = torch.cat([b_hh[2 * hs :, None], w_hh[2 * hs :]], 1)
    return w_rz, w_gin, w_ghn


def propagate(
    adj: torch.Tensor,
    feats: torch.Tensor,
    message: torch.nn.Linear,
    gru: torch.nn.GRUCell,
    steps: int,
    low_precision: bool = False,
) -> torch.Tensor:
    """h(T) [B, n, H] where h(0) = feats [B, n, k] zero-padded to the GRU's hidden size;
    ``low_precision``: bfloat16 GEMM operands (see the module docstring)."""
    w = fold_weights(
        message.weight, message.bias, gru.weight_ih, gru.weight_hh, gru.bias_ih, gru.bias_hh
    )
    out: torch.Tensor = GatedPropagation.apply(adj, feats, *w, steps, low_precision)
    return out
