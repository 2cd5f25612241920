"""The 1-GNN layer of Morris et al. (2019), Eq. (3) of the paper.

    z_t^h = \\sigma\\big( W_1^h z_t^{h-1} + b^h
                        + W_2^h \\, \\mathrm{agg}(\\{ z_i^{h-1} \\mid i \\in N(o_t) \\}) \\big)

The neighbourhood N(o_t) arrives in one of three forms that give the same numbers:

- dense: a (B, T, M) tensor, entry [b, t, i] = 1 when vertex i is a neighbour of new vertex t
  (or the learned prior's straight-through weight); aggregation is a masked matrix product,
  fast when T * M is small;
- sparse: an :class:`~gcmlite.core.graph.Edges` list; aggregation gathers the ``|E|`` neighbour rows and
  adds them up with ``index_add`` / ``scatter_reduce``, fast for long episodes and bounded priors;
- shifted: a :class:`~gcmlite.core.graph.Shifts` (fixed look-backs, the temporal prior); aggregation
  adds shifted slices of the keys, the cheapest of the three when it applies.

An empty neighbourhood aggregates to the zero vector for every aggregation, so the layer
decomposes into the MLP sigma(W_1 z + b), as the paper notes.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from .fused import shifted_graph_conv
from .graph import Edges, Shifts

__all__ = ["GraphConv", "aggregate_dense", "aggregate_sparse", "aggregate_shifts", "AGGREGATIONS"]

AGGREGATIONS = ("sum", "mean", "max")


def check_aggregation(aggregation: str) -> str:
    if aggregation not in AGGREGATIONS:
        raise ValueError(f"unknown aggregation {aggregation!r}; choose one of {AGGREGATIONS}")
    return aggregation


def aggregate_dense(adjacency: Tensor, keys: Tensor, aggregation: str) -> Tensor:
    """agg over neighbourhoods given as a (B, T, M) 0/1 or weight matrix; keys (B, M, F) -> (B, T, F)."""
    check_aggregation(aggregation)
    w = adjacency.to(keys.dtype)  # (B, T, M)
    if aggregation == "max":
        selected = (w != 0)[..., None]  # (B, T, M, 1)
        messages = w[..., None] * keys[:, None]  # (B, T, M, F)
        out = messages.masked_fill(~selected, float("-inf")).amax(dim=2)  # (B, T, F)
        return torch.where(selected.any(dim=2), out, torch.zeros_like(out))
    total = torch.bmm(w, keys)  # (B, T, F)
    if aggregation == "mean":
        degree = w.sum(dim=2, keepdim=True)  # (B, T, 1)
        total = total / torch.where(degree != 0, degree, torch.ones_like(degree))
    return total


def aggregate_sparse(edges: Edges, keys: Tensor, num_queries: int, aggregation: str) -> Tensor:
    """agg over an edge list; keys (B, M, F) -> (B, T, F) with T = num_queries."""
    check_aggregation(aggregation)
    B, M, F = keys.shape
    flat_keys = keys.reshape(B * M, F)
    target = edges.batch * num_queries + edges.query  # (E,) row in the (B*T, F) output
    messages = flat_keys.index_select(0, edges.batch * M + edges.key)  # (E, F)
    if edges.weight is not None:
        messages = messages * edges.weight[:, None].to(keys.dtype)
    out = keys.new_zeros(B * num_queries, F)
    if aggregation == "max":
        if edges.weight is not None:  # unselected learned edges carry weight 0: not neighbours
            keep = edges.weight != 0
            messages, target = messages[keep], target[keep]
        index = target[:, None].expand(-1, F)
        # Start from -inf, not 0: scatter_reduce's backward splits the gradient with a tied
        # starting value even with include_self=False (torch 2.13), and messages can be 0.
        out = out.new_full(out.shape, float("-inf")).scatter_reduce(0, index, messages, reduce="amax", include_self=False)
        has_edge = torch.zeros(B * num_queries, dtype=torch.bool, device=keys.device)
        has_edge[target] = True
        out = torch.where(has_edge[:, None], out, torch.zeros_like(out))
    else:
        out = out.index_add(0, target, messages)
        if aggregation == "mean":
            w = edges.weight if edges.weight is not None else keys.new_ones(len(edges))
            degree = keys.new_zeros(B * num_queries).index_add(0, target, w.to(keys.dtype))
            out = out / torch.where(degree != 0, degree, torch.ones_like(degree))[:, None]
    return out.reshape(B, num_queries, F)


def aggregate_shifts(shifts: Shifts, keys: Tensor, num_queries: int, aggregation: str) -> Tensor:
    """agg over fixed look-backs (the temporal prior); keys (B, M, F) -> (B, T, F)."""
    check_aggregation(aggregation)
    if not shifts.offsets:  # no neighbours: every aggregation gives zeros
        return keys.new_zeros(keys.shape[0], num_queries, keys.shape[2])
    T, cmax = num_queries, max(shifts.offsets)
    N = keys.shape[1] - T  # stored columns before the new vertices
    if N < cmax:  # too few columns to look back on: pad with zeros on the left
        keys = nn.functional.pad(keys, (0, 0, cmax - N, 0))
    M = keys.shape[1]
    valid = shifts.valid[..., None]  # (B, T, C, 1)
    looked = [keys[:, M - T - c:M - c] for c in shifts.offsets]  # each (B, T, F): c steps back
    if aggregation == "max":
        out = None
        for j, k in enumerate(looked):
            k = k.masked_fill(~valid[:, :, j], float("-inf"))
            out = k if out is None else torch.maximum(out, k)
        return torch.where(valid.any(dim=2), out, torch.zeros_like(out))
    # A look-back that lands on padding reads zeros, which a sum ignores; masking is only
    # needed where a real column is not a neighbour (an episode boundary or an empty slot).
    c = torch.tensor(shifts.offsets, device=keys.device)
    real = torch.arange(T, device=keys.device)[:, None] >= c - N  # (T, C): not padding
    w = valid.to(keys.dtype)
    if bool((~shifts.valid & real).any()):
        looked = [k * w[:, :, j] for j, k in enumerate(looked)]
    total = looked[0]
    for k in looked[1:]:
        total = total + k
    if aggregation == "mean":
        degree = w.sum(dim=2)  # (B, T, 1)
        total = total / torch.where(degree != 0, degree, torch.ones_like(degree))
    return total


class GraphConv(nn.Module):
    """One 1-GNN layer (Eq. 3): root weights W_1, b and neighbourhood weights W_2.

    Args:
        in_size: ``|z^{h-1}|``, the input feature size.
        out_size: ``|z^h|``, the output feature size.
        aggregation: ``"sum"``, ``"mean"`` or ``"max"`` over the neighbourhood.
        activation: sigma; ``torch.tanh`` as in the paper.

    ``forward(queries, keys, neighbours)``: queries (B, T, in) are z^{h-1} of the new vertices,
    keys (B, M, in) are z^{h-1} of every vertex they may link to, and neighbours is a dense
    (B, T, M) tensor, an :class:`Edges` list or a :class:`Shifts`. Returns (B, T, out).
    """

    def __init__(self, in_size: int, out_size: int, aggregation: str = "sum", activation=torch.tanh):
        super().__init__()
        self.aggregation = check_aggregation(aggregation)
        self.root = nn.Linear(in_size, out_size)  # W_1^h, b^h
        self.neighbour = nn.Linear(in_size, out_size, bias=False)  # W_2^h
        self.activation = activation

    @property
    def fusable(self) -> bool:
        """Whether fixed look-backs take the fused path (:meth:`shifted`): a sum or mean with tanh."""
        return self.aggregation != "max" and self.activation is torch.tanh

    def shifted(self, queries: Tensor, stored: Tensor, shifts: Shifts) -> Tensor:
        """The layer over fixed look-backs in one fused autograd node (:mod:`gcmlite.core.fused`):
        ``queries`` (B, T, in) are the new vertices, ``stored`` (B, N, in) the columns stored
        before them (only the last max(offsets) are read). The same numbers as ``forward``."""
        N = stored.shape[1]
        S = min(N, max(shifts.offsets, default=0))
        weight = shifts.weights(self.aggregation, queries.dtype)
        return shifted_graph_conv(queries, stored[:, N - S:], self.root.weight, self.root.bias,
                                  self.neighbour.weight, weight, shifts.offsets)

    def forward(self, queries: Tensor, keys: Tensor, neighbours: Tensor | Edges | Shifts,
                stored: Tensor | None = None) -> Tensor:
        """``stored``: with fixed look-backs, the stored columns before the queries as the caller
        holds them (GCM passes its state's), so the fused path need not slice them from keys."""
        T = queries.shape[1]
        if isinstance(neighbours, Shifts) and self.fusable:
            # The last T keys are the new vertices themselves: the queries stand for them.
            if keys.shape[1] < T or keys.shape[0] != queries.shape[0]:
                raise ValueError(f"keys {tuple(keys.shape)} must end with the {T} queries {tuple(queries.shape)}")
            return self.shifted(queries, keys[:, :keys.shape[1] - T] if stored is None else stored, neighbours)
        if isinstance(neighbours, Shifts):
            agg = aggregate_shifts(neighbours, keys, T, self.aggregation)
        elif isinstance(neighbours, Edges):
            agg = aggregate_sparse(neighbours, keys, T, self.aggregation)
        else:
            agg = aggregate_dense(neighbours, keys, self.aggregation)
        out = self.root(queries)  # (B, T, out): W_1 z + b
        # + W_2 agg, accumulated in place by the matrix multiply: the same numbers as adding
        # the two linear layers' outputs, with one pass over memory fewer.
        out.view(-1, out.shape[-1]).addmm_(agg.reshape(-1, agg.shape[-1]), self.neighbour.weight.t())
        return self.activation(out)  # (B, T, out)

    def extra_repr(self) -> str:
        return f"{self.root.in_features}, {self.root.out_features}, aggregation={self.aggregation!r}"
