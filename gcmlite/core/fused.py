"""The temporal prior's graph layer in one autograd node, with its backward written out.

With fixed look-backs c (the temporal prior), Eq. (3) of the paper for the T new vertices is

    a_t = sum_c  w_c(t) z_{t-c},        z_t^h = tanh(W_1 z_t + b + W_2 a_t)

with w_c(t) = 1 for a sum (1 over the degree ``|N(o_t)|`` for a mean) where t - c is a
neighbour and 0 where it is not (before the episode's start). So a layer's forward is: add
the C shifted slices of the keys into one buffer a (one fused multiply-add each), two matrix
products accumulated into one output, and the activation. Its backward reads that the other way: the gradients of z
and of a (two products), the slices of a's gradient added back onto the keys they came from,
and the weights' gradients (two more). Autograd would record a dozen nodes for this and fill
a zero gradient buffer for every shifted slice; here there is one node, every buffer is
contiguous and written once.

tanh is computed as 2 sigmoid(2x) - 1 (the same function, within 2e-7 in float32), which is
about twice as fast as ``torch.tanh`` on the CPUs we measured (``python -m gcmlite.bench``)
once the layer has more than a few thousand outputs; an acting step, which has a few hundred,
calls ``torch.tanh``. An acting step also sums its look-backs in one multiply and one sum
instead of a multiply-add per look-back: at that size the cost of a step is the number of
operators it calls, not the arithmetic.

A look-back of new vertex t lands either on an earlier new vertex or on one of the state's
last stored columns; ``stored`` holds the last S = min(N, max c) of them, the only ones a
look-back can reach.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["shifted_graph_conv", "fast_tanh"]


#: Below this many outputs (an acting step: a few rows of one vertex), ``torch.tanh`` is the
#: cheaper of the two: the sigmoid form's three operator calls cost more than they save. The
#: two cross at about 3,000 elements on the CPUs we measured.
SMALL = 3_000


def fast_tanh(x: Tensor) -> Tensor:
    """tanh(x) as 2 sigmoid(2x) - 1."""
    return _tanh_of_half(x * 2)


def _tanh_of_half(doubled: Tensor) -> Tensor:
    """tanh(doubled / 2), in place: 2 sigmoid(doubled) - 1. The layer hands it 2 pre, the 2
    folded into its matrix products, so the activation costs no extra pass."""
    return doubled.sigmoid_().mul_(2).sub_(1)


def _sources(c: int, S: int, T: int):
    """For look-back c: (new rows fed by earlier new vertices, as (dst_lo, src_lo, n)), and
    (new rows fed by stored columns, as (dst_lo, src_lo, n)); n = 0 where there are none."""
    from_new = (c, 0, max(T - c, 0))
    lo, hi = max(c - S, 0), min(c, T)
    from_stored = (lo, S + lo - c, max(hi - lo, 0))
    return from_new, from_stored


def _accumulate(target: Tensor, source: Tensor, weight: Tensor | None) -> None:
    """target += source * weight, in place (one kernel)."""
    if weight is None:
        target.add_(source)
    else:
        target.addcmul_(source, weight)


def _forward(new, stored, root_weight, bias, neighbour_weight, weight, offsets) -> tuple[Tensor, Tensor]:
    """(y, a): the layer's output (B, T, H) and the aggregate a (B, T, F) it read."""
    B, T, F = new.shape
    S = stored.shape[1]
    if T == 1 and S and offsets == tuple(range(1, S + 1)):
        # An acting step whose look-backs 1..S are the S stored columns: a is their weighted
        # sum in one multiply and one sum (the weights flipped: column S - c is look-back c).
        looked = stored if weight is None else stored * weight.reshape(B, S, 1).flip(1)
        agg = looked.sum(1, keepdim=True)
    else:
        agg = _aggregate(new, stored, weight, offsets)
    if B * T * root_weight.shape[0] < SMALL:  # one tanh costs less than three passes
        y = torch.addmm(bias, new.view(B * T, F), root_weight.t())
        y.addmm_(agg.view(B * T, F), neighbour_weight.t())
        return y.view(B, T, -1).tanh_(), agg
    # tanh(pre) = 2 sigmoid(2 pre) - 1, with the 2 folded into the matrix products
    y = torch.addmm(bias, new.view(B * T, F), root_weight.t(), beta=2, alpha=2)
    y.addmm_(agg.view(B * T, F), neighbour_weight.t(), alpha=2)
    return _tanh_of_half(y.view(B, T, -1)), agg


def _aggregate(new, stored, weight, offsets) -> Tensor:
    """a (B, T, F): the weighted sum of the look-backs of every new vertex."""
    B, T, F = new.shape
    S = stored.shape[1]
    agg = new.new_empty(B, T, F)  # a: the first look-back's slice is written, the rest added
    for j, c in enumerate(offsets):
        w = None if weight is None else weight[:, :, j:j + 1]
        (d, s, n), stored_part = _sources(c, S, T)
        if j == 0:
            agg[:, :d].zero_()
            if n:
                if w is None:
                    agg[:, d:].copy_(new[:, s:s + n])
                elif torch.compiler.is_compiling():  # Dynamo refuses out= views; the same numbers
                    agg[:, d:] = new[:, s:s + n] * w[:, d:]
                else:
                    torch.mul(new[:, s:s + n], w[:, d:], out=agg[:, d:])
        elif n:
            _accumulate(agg[:, d:d + n], new[:, s:s + n], None if w is None else w[:, d:d + n])
        d, s, n = stored_part
        if n:
            _accumulate(agg[:, d:d + n], stored[:, s:s + n], None if w is None else w[:, d:d + n])
    if not offsets:
        agg.zero_()
    return agg


def _weight_grad(g: Tensor, inputs: Tensor) -> Tensor:
    """g^T inputs, (H, F), for g (R, H) and inputs (R, F), computed as (inputs^T g)^T: the same
    numbers, but with few input features (an observation of 4) the product in this order is
    about ten times faster on the CPUs we measured."""
    return (inputs.t() @ g).t().contiguous()


class ShiftedGraphConv(torch.autograd.Function):
    """y = tanh(new W_1^T + b + a W_2^T), a = sum_c shift_c([stored, new]) * weight[..., c]."""

    @staticmethod
    def forward(ctx, new, stored, root_weight, bias, neighbour_weight, weight, offsets):
        y, agg = _forward(new, stored, root_weight, bias, neighbour_weight, weight, offsets)
        ctx.offsets, ctx.sizes = offsets, (*new.shape, stored.shape[1])
        ctx.save_for_backward(new, agg, root_weight, neighbour_weight, weight, y)
        return y

    @staticmethod
    def backward(ctx, grad_y):
        new, agg, root_weight, neighbour_weight, weight, y = ctx.saved_tensors
        B, T, F, S = ctx.sizes
        g = torch.ops.aten.tanh_backward(grad_y, y).reshape(B * T, -1)  # d pre = grad_y (1 - y^2)
        grad_new = grad_stored = grad_root = grad_bias = grad_neighbour = None
        if ctx.needs_input_grad[0] or ctx.needs_input_grad[1]:
            grad_new = (g @ root_weight).view(B, T, F)  # through W_1 z_t
            d_agg = (g @ neighbour_weight).view(B, T, F)  # through a_t, then back along the look-backs
            grad_stored = grad_new.new_zeros(B, S, F)
            for j, c in enumerate(ctx.offsets):
                w = None if weight is None else weight[:, :, j:j + 1]
                for (d, s, n), target in zip(_sources(c, S, T), (grad_new, grad_stored)):
                    if n:
                        _accumulate(target[:, s:s + n], d_agg[:, d:d + n], None if w is None else w[:, d:d + n])
        if ctx.needs_input_grad[2]:
            grad_root = _weight_grad(g, new.view(B * T, F))
        if ctx.needs_input_grad[4]:
            grad_neighbour = _weight_grad(g, agg.view(B * T, F))
        if ctx.needs_input_grad[3]:
            grad_bias = g.sum(dim=0)
        return grad_new, grad_stored, grad_root, grad_bias, grad_neighbour, None, None


def shifted_graph_conv(new: Tensor, stored: Tensor, root_weight: Tensor, bias: Tensor, neighbour_weight: Tensor,
                       weight: Tensor | None, offsets: tuple[int, ...]) -> Tensor:
    """One tanh 1-GNN layer over fixed look-backs: ``new`` (B, T, F) the new vertices' inputs,
    ``stored`` (B, S, F) the last stored columns before them, ``weight`` (B, T, C) the weight
    of each look-back (0 where it is not a neighbour, 1/degree for a mean; None: all 1).
    Returns (B, T, H)."""
    new = new if new.is_contiguous() else new.contiguous()  # stored is only sliced: any strides do
    if not torch.is_grad_enabled():  # acting: no graph to record
        return _forward(new, stored, root_weight, bias, neighbour_weight, weight, tuple(offsets))[0]
    return ShiftedGraphConv.apply(new, stored, root_weight, bias, neighbour_weight, weight, tuple(offsets))
