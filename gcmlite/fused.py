"""The temporal prior's graph layer in one autograd node, with its backward written out.

With fixed look-backs c (the temporal prior), Eq. (3) of the paper for the T new vertices is

    a_t = sum_c  w_c(t) z_{t-c},        z_t^h = tanh(W_1 z_t + b + W_2 a_t) = tanh([z_t | a_t] W^T + b)

with w_c(t) = 1 for a sum (1/|N(o_t)| for a mean) where t - c is a neighbour and 0 where it is
not (before the episode's start), and W = [W_1 | W_2] the two weight matrices side by side.
So a layer's forward is: write z and the C shifted slices of the keys into one buffer
[z | a], one matrix product with W, and the activation. Its backward reads that the other
way: one product for the gradient of [z | a], the shifted slices of the a-half added back
onto the keys they came from, and one product for the weights. Autograd would record a
dozen nodes for this and fill a zero gradient buffer for every shifted slice; here there is
one node, and every buffer is written once.

tanh is computed as 2 sigmoid(2x) - 1 (the same function, within 2e-7 in float32), which is
about twice as fast as ``torch.tanh`` on the CPUs we measured (``python -m gcmlite.bench``).

A look-back of new vertex t lands either on an earlier new vertex or on one of the state's
last stored columns; ``stored`` holds the last S = min(N, max c) of them, the only ones a
look-back can reach.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["shifted_graph_conv", "fast_tanh"]


def fast_tanh(x: Tensor) -> Tensor:
    """tanh(x) as 2 sigmoid(2x) - 1."""
    return torch.sigmoid(x * 2).mul_(2).sub_(1)


def _sources(c: int, S: int, T: int):
    """For look-back c: (new rows fed by earlier new vertices, as (dst_lo, src_lo, n)), and
    (new rows fed by stored columns, as (dst_lo, src_lo, n)); n = 0 where there are none."""
    from_new = (c, 0, max(T - c, 0))
    lo, hi = max(c - S, 0), min(c, T)
    from_stored = (lo, S + lo - c, max(hi - lo, 0))
    return from_new, from_stored


class ShiftedGraphConv(torch.autograd.Function):
    """y = tanh([new | a] W^T + b), a = sum_c shift_c([stored, new]) * weight[..., c]."""

    @staticmethod
    def forward(ctx, new, stored, root_weight, bias, neighbour_weight, weight, offsets):
        B, T, F = new.shape
        S = stored.shape[1]
        both = new.new_empty(B, T, 2 * F)  # [z | a]
        both[..., :F] = new
        agg = both[..., F:]
        agg.zero_()
        for j, c in enumerate(offsets):
            w = None if weight is None else weight[:, :, j:j + 1]
            for (d, s, n), source in zip(_sources(c, S, T), (new, stored)):
                if n:
                    src = source[:, s:s + n]
                    agg[:, d:d + n] += src if w is None else src * w[:, d:d + n]
        W = torch.cat([root_weight, neighbour_weight], dim=1)  # (H, 2F)
        # tanh(pre) = 2 sigmoid(2 pre) - 1, with the 2 folded into the matrix product
        y = torch.addmm(bias, both.view(B * T, 2 * F), W.t(), beta=2, alpha=2).view(B, T, -1)
        y.sigmoid_().mul_(2).sub_(1)
        ctx.offsets, ctx.sizes = offsets, (B, T, F, S)
        ctx.save_for_backward(both, W, weight, y)
        return y

    @staticmethod
    def backward(ctx, grad_y):
        both, W, weight, y = ctx.saved_tensors
        B, T, F, S = ctx.sizes
        g = torch.ops.aten.tanh_backward(grad_y, y).reshape(B * T, -1)  # d pre = grad_y (1 - y^2)
        grad_new = grad_stored = grad_root = grad_bias = grad_neighbour = None
        if ctx.needs_input_grad[0] or ctx.needs_input_grad[1]:
            d_both = (g @ W).view(B, T, 2 * F)
            grad_new = d_both[..., :F]  # a view: the a-half's gradients are added onto it below
            grad_stored = grad_new.new_zeros(B, S, F)
            d_agg = d_both[..., F:]
            for j, c in enumerate(ctx.offsets):
                w = None if weight is None else weight[:, :, j:j + 1]
                for (d, s, n), target in zip(_sources(c, S, T), (grad_new, grad_stored)):
                    if n:
                        src = d_agg[:, d:d + n]
                        target[:, s:s + n] += src if w is None else src * w[:, d:d + n]
        if ctx.needs_input_grad[2] or ctx.needs_input_grad[4]:
            grad_W = g.t() @ both.view(B * T, 2 * F)  # (H, 2F)
            grad_root, grad_neighbour = grad_W[:, :F], grad_W[:, F:]
        if ctx.needs_input_grad[3]:
            grad_bias = g.sum(dim=0)
        return grad_new, grad_stored, grad_root, grad_bias, grad_neighbour, None, None


def shifted_graph_conv(new: Tensor, stored: Tensor, root_weight: Tensor, bias: Tensor, neighbour_weight: Tensor,
                       weight: Tensor | None, offsets: tuple[int, ...]) -> Tensor:
    """One tanh 1-GNN layer over fixed look-backs: ``new`` (B, T, F) the new vertices' inputs,
    ``stored`` (B, S, F) the last stored columns before them, ``weight`` (B, T, C) the weight
    of each look-back (0 where it is not a neighbour, 1/degree for a mean; None: all 1).
    Returns (B, T, H)."""
    return ShiftedGraphConv.apply(new.contiguous(), stored.contiguous(), root_weight, bias, neighbour_weight,
                                  weight, tuple(offsets))
