"""Topological priors: the paper's Table 1, and the union of Eq. (4).

A prior Phi maps the vertices so far to the neighbourhood of each new vertex,

    N(o_t) = \\bigcup_{i=1}^{k} \\Phi_i(V_t) \\subseteq \\{1, \\dots, t-1\\},

and priors combine with ``|``. Every prior here is an ``nn.Module`` with two faces:

- ``dense(v)`` returns a (B, T, M) bool mask: entry [b, t, i] is True when column i is a
  neighbour of the t-th new vertex of row b (see :class:`~gcmlite.core.graph.Vertices`);
- ``sparse(v)`` returns the same neighbourhood as an :class:`~gcmlite.core.graph.Edges` list.

Each prior implements whichever face is natural and inherits the other. Priors whose
neighbourhoods are bounded (empty, temporal) build their edge list directly in O(T); the
pairwise ones (dense, spatial, latent, identity) compare all pairs, O(T * M), as the table's
definitions do.

For a custom prior, the reader's face is :class:`VertexPrior`: a function of the episode so
far, V_t = (o_1, ..., o_t), that returns neighbour indices, exactly as in the paper's appendix.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import Tensor, nn

from .graph import Edges, Shifts, Vertices

__all__ = ["Prior", "EmptyPrior", "DensePrior", "TemporalPrior", "SpatialPrior", "LatentPrior",
           "IdentityPrior", "VertexPrior", "UnionPrior", "dense_to_edges", "edges_to_dense"]

Selector = int | slice | Sequence[int] | Callable[[Tensor], Tensor]


def check_selector(selector, name: str) -> None:
    """Refuse, when a prior is built, what cannot pick features (``name`` begins the message)."""
    ok = callable(selector) or isinstance(selector, (int, slice)) or (
        isinstance(selector, (list, tuple)) and len(selector) > 0 and all(isinstance(i, int) for i in selector))
    if not ok or isinstance(selector, bool):
        raise TypeError(f"{name} must be an int, a slice, a non-empty sequence of ints or a function of the "
                        f"observations; got {selector!r}")


def select(obs: Tensor, selector: Selector, name: str = "selector") -> Tensor:
    """Features picked from observations (B, M, F): an index, slice or index list -> (B, M, P),
    or a function of the observations (its result as it is). An index or slice beyond the F
    features of the observation, or a slice that picks none, is an error naming ``name``
    (never an empty key, which would make every vertex alike)."""
    if callable(selector):
        return selector(obs)
    F = obs.shape[-1]
    if isinstance(selector, slice):
        if not list(range(F))[selector] or (selector.stop is not None and selector.stop > F):
            raise ValueError(f"{name} {selector} selects features beyond the {F} features of the observation")
        return obs[..., selector]
    indices = [selector] if isinstance(selector, int) else list(selector)
    if not all(-F <= i < F for i in indices):
        raise ValueError(f"{name} {selector!r} selects features beyond the {F} features of the observation")
    return obs[..., indices]


def dense_to_edges(mask: Tensor) -> Edges:
    """(B, T, M) bool mask or weights -> Edges (row-major order)."""
    b, q, k = (mask != 0).nonzero(as_tuple=True)
    weight = None if mask.dtype == torch.bool else mask[b, q, k]
    return Edges(b, q, k, weight)


def edges_to_dense(edges: Edges, shape: tuple[int, int, int], device=None) -> Tensor:
    """Edges -> (B, T, M) bool mask, or float weights if the edges carry weights."""
    if edges.weight is None:
        out = torch.zeros(shape, dtype=torch.bool, device=device)
        out[edges.batch, edges.query, edges.key] = True
        return out
    out = torch.zeros(shape, dtype=edges.weight.dtype, device=device)
    return out.index_put((edges.batch, edges.query, edges.key), edges.weight, accumulate=True)


class Prior(nn.Module):
    """Base class. Subclasses override ``dense`` or ``sparse`` (or both)."""

    #: True when ``sparse`` is the cheaper face (bounded neighbourhoods, built in O(T)).
    sparse_native = False
    #: True when the edges depend on random draws (read from the memory state's noise seed);
    #: only then does ``GCM.initial_state`` draw seeds from a random generator.
    noisy = False

    def dense(self, v: Vertices) -> Tensor:
        B, M = v.time.shape
        return edges_to_dense(self.sparse(v), (B, v.num_new, M), v.obs.device)

    def sparse(self, v: Vertices) -> Edges:
        if type(self).dense is Prior.dense:
            raise NotImplementedError(f"{type(self).__name__} must override dense() or sparse()")
        return dense_to_edges(self.dense(v))

    def forward(self, v: Vertices, form: str = "dense") -> Tensor | Edges | Shifts:
        if form == "shifted":
            if not hasattr(self, "shifts"):
                raise ValueError(f"{type(self).__name__} has no shifted form (only fixed look-backs, "
                                 "as the temporal and empty priors have, do); use form='dense' or 'sparse'")
            return self.shifts(v)
        return self.sparse(v) if form == "sparse" else self.dense(v)

    def __or__(self, other: "Prior") -> "UnionPrior":
        if not isinstance(other, Prior):
            return NotImplemented
        mine = self.priors if isinstance(self, UnionPrior) else [self]
        theirs = other.priors if isinstance(other, UnionPrior) else [other]
        return UnionPrior([*mine, *theirs])


class EmptyPrior(Prior):
    """Eq. (5): N(o_t) = {}; GCM decomposes into an MLP."""

    sparse_native = True

    def dense(self, v: Vertices) -> Tensor:
        B, M = v.time.shape
        return torch.zeros(B, v.num_new, M, dtype=torch.bool, device=v.obs.device)

    def sparse(self, v: Vertices) -> Edges:
        e = torch.zeros(0, dtype=torch.long, device=v.obs.device)
        return Edges(e, e, e)

    def shifts(self, v: Vertices) -> Shifts:
        """No look-backs at all: the cheapest form, whatever the episode's length."""
        return Shifts((), torch.zeros(v.obs.shape[0], v.num_new, 0, dtype=torch.bool, device=v.obs.device))


class DensePrior(Prior):
    """Eq. (6): N(o_t) = {1, ..., t-1}, every earlier vertex of the episode.

    Args:
        self_edges: also link each vertex to itself (off by default, as in the table).
    """

    def __init__(self, self_edges: bool = False):
        super().__init__()
        self.self_edges = self_edges

    def dense(self, v: Vertices) -> Tensor:
        return v.candidates(self_edges=self.self_edges)

    def extra_repr(self) -> str:
        return f"self_edges={self.self_edges}"


class TemporalPrior(Prior):
    """Eq. (7): N(o_t) = {t - c : c in offsets, t - c >= 1}.

    Args:
        offsets: the look-backs c, e.g. (1, 2) for the paper's cartpole prior {t-1, t-2}.
    """

    sparse_native = True

    def __init__(self, offsets: int | Sequence[int] = (1,)):
        super().__init__()
        if isinstance(offsets, int):
            offsets = (offsets,)
        elif isinstance(offsets, (list, tuple, range)):
            offsets = tuple(offsets)
        if not isinstance(offsets, tuple) or not offsets or any(
                not isinstance(c, int) or isinstance(c, bool) or c < 1 for c in offsets):
            raise ValueError(f"TemporalPrior offsets must be positive integers; got {offsets!r}")
        self.offsets = tuple(sorted(set(offsets)))
        self.register_buffer("_offsets", torch.tensor(self.offsets), persistent=False)  # (C,), on the module's device

    def sparse(self, v: Vertices) -> Edges:
        M = v.num_columns
        T = v.num_new
        q_time = v.new_time  # (B, T)
        c = torch.tensor(self.offsets, device=v.obs.device)  # (C,)
        # Columns of one episode are contiguous, so t - c is c columns to the left.
        ok = q_time[:, :, None] >= c  # (B, T, C)
        b, q, j = ok.nonzero(as_tuple=True)
        key = (M - T) + q - c[j]
        return Edges(b, q, key)

    def shifts(self, v: Vertices) -> Shifts:
        if v.whole_episodes:  # one episode per row, from its first step:
            valid = torch.arange(v.num_new, device=v.obs.device)[:, None] >= self._offsets  # c from step c on
            return Shifts(self.offsets, valid.expand(v.obs.shape[0], -1, -1), full=True)
        return Shifts(self.offsets, v.new_time[:, :, None] >= self._offsets)  # (B, T, C)

    def dense(self, v: Vertices) -> Tensor:
        T = v.num_new
        lag = v.time[:, -T:, None] - v.time[:, None, :]  # (B, T, M)
        hit = torch.zeros_like(lag, dtype=torch.bool)
        for c in self.offsets:
            hit |= lag == c
        return hit & v.candidates()

    def extra_repr(self) -> str:
        return f"offsets={self.offsets}"


class SpatialPrior(Prior):
    """Eq. (8): N(o_t) = {i : ||p(o_i) - p(o_t)||_2 <= c, 0 < i < t}.

    Distances within a few float roundings of c count as c (8 machine epsilons of c plus the
    largest coordinate of each of the two positions): positions rounded to float32 still link
    at exactly the radius. The slack covers the rounding of the positions, not drift that a world
    accumulates by integrating steps in low precision.

    Args:
        radius: c, in the units of the position.
        position: p, which features of an observation are its position: an index, a slice, a
            list of indices, or a function (B, M, F) -> (B, M, P).
        query: q, the point around which a new vertex looks for its neighbours, selected or
            computed from its observation as ``position`` is; None (the paper's prior): its own
            position. With q(o_t) the place a step ahead, N(o_t) holds the earlier observations
            taken there: ``||p(o_i) - q(o_t)|| <= c``.
    """

    def __init__(self, radius: float, position: Selector, query: Selector | None = None):
        super().__init__()
        if not radius >= 0:
            raise ValueError(f"SpatialPrior radius must be >= 0; got {radius!r}")
        check_selector(position, "SpatialPrior position")
        if query is not None:
            check_selector(query, "SpatialPrior query")
        self.radius = float(radius)
        self.position, self.query = position, query

    def dense(self, v: Vertices) -> Tensor:
        p = select(v.obs, self.position, "SpatialPrior position")  # (B, M, P)
        if p.shape[:-1] != v.obs.shape[:-1] or p.dim() != 3:
            B, M, _ = v.obs.shape
            raise ValueError(f"SpatialPrior position function returned shape {tuple(p.shape)}; expected ({B}, {M}, P)")
        q = p[:, -v.num_new:] if self.query is None else select(v.obs[:, -v.num_new:], self.query, "SpatialPrior query")
        if q.shape != (p.shape[0], v.num_new, p.shape[-1]):  # (B, T, P): where each new vertex looks
            raise ValueError(f"SpatialPrior query returned shape {tuple(q.shape)}; expected {(p.shape[0], v.num_new, p.shape[-1])}")
        # Exact distances: cdist's default switches to a faster matmul formula past 25 points,
        # whose rounding flips pairs that lie near the radius.
        d = torch.cdist(q, p, compute_mode="donot_use_mm_for_euclid_dist")  # (B, T, M)
        # Pairs at the radius link whatever the rounding of their positions: a world that steps
        # 0.25 m stores positions rounded to float32, and such a step then measures a few
        # roundings (eps * |p|) above or below 0.25. The slack depends on the pair alone.
        big_q, big_p = (x.abs().amax(-1) if x.shape[-1] else x.new_zeros(x.shape[:-1]) for x in (q, p))  # (B, n)
        s = 8 * (torch.finfo(d.dtype).eps if d.is_floating_point() else 0.0)
        # d <= c + s (c + |q| + |p|), with each side's share moved to its side: two passes over (B, T, M)
        return (d - s * big_p[:, None, :] <= (self.radius + s * (self.radius + big_q))[:, :, None]) & v.candidates()

    def extra_repr(self) -> str:
        return f"radius={self.radius}" + ("" if self.query is None else ", query")


class LatentPrior(Prior):
    """Eq. (9): N(o_t) = {i : d(e(o_i), e(o_t)) < c, 0 < i < t}.

    Args:
        encoder: e, a function or module (B, M, F) -> (B, M, E); ``None`` uses o itself.
        threshold: c; vertices *closer* than c are linked.
        distance: d, ``"cosine"`` (1 - cosine similarity, in [0, 2]) or ``"l2"``.

    The edges are hard 0/1 decisions, so no gradient reaches the encoder through them.
    """

    DISTANCES = ("cosine", "l2")

    def __init__(self, encoder: Callable[[Tensor], Tensor] | None, threshold: float, distance: str = "cosine"):
        super().__init__()
        if distance not in self.DISTANCES:
            raise ValueError(f"unknown distance {distance!r}; choose one of {self.DISTANCES}")
        self.encoder = encoder
        self.threshold = float(threshold)
        self.distance = distance

    def dense(self, v: Vertices) -> Tensor:
        e = v.obs if self.encoder is None else self.encoder(v.obs)  # (B, M, E)
        q = e[:, -v.num_new:]  # (B, T, E)
        if self.distance == "cosine":
            unit = nn.functional.normalize(e, dim=-1)
            d = 1 - unit[:, -v.num_new:] @ unit.transpose(1, 2)  # (B, T, M)
        else:
            d = torch.cdist(q, e, compute_mode="donot_use_mm_for_euclid_dist")
        return (d < self.threshold) & v.candidates()

    def extra_repr(self) -> str:
        return f"threshold={self.threshold}, distance={self.distance!r}"


class IdentityPrior(Prior):
    """Eq. (10): N(o_t) = {i : a(o_i) = b(o_t), 0 < i < t}.

    Args:
        a: the key read from each past vertex (index, slice, index list or function).
        b: the key read from the new vertex; defaults to ``a``.
        ignore: a key value that never links (e.g. the code of "no card"); None links all.
    Keys with several features match when every feature is equal.
    """

    def __init__(self, a: Selector, b: Selector | None = None, ignore: float | None = None):
        super().__init__()
        self.a, self.b, self.ignore = a, (a if b is None else b), ignore

    def dense(self, v: Vertices) -> Tensor:
        ka = select(v.obs, self.a)  # (B, M, P)
        kb = select(v.new_obs, self.b)  # (B, T, P)
        if ka.dim() == 2:
            ka, kb = ka[..., None], kb[..., None]
        if ka.shape[-1] != kb.shape[-1]:
            raise ValueError(f"IdentityPrior keys differ in size: a gives {ka.shape[-1]}, b gives {kb.shape[-1]}")
        same = (kb[:, :, None, :] == ka[:, None, :, :]).all(dim=-1)  # (B, T, M)
        if self.ignore is not None:  # a(o_i) = b(o_t) = ignore is no match (checking a suffices)
            same &= ~(ka == self.ignore).all(dim=-1)[:, None, :]
        return same & v.candidates()

    def extra_repr(self) -> str:
        return f"a={self.a!r}, b={self.b!r}, ignore={self.ignore!r}"


class VertexPrior(Prior):
    """A prior written one vertex at a time, as in the paper's appendix.

    Override ``neighbours(V)`` or pass ``fn``: V is (t, F), the episode so far with the new
    observation last (V[-1] = o_t); return the neighbours among V[:-1] as an index tensor, a
    ``torch.where`` result, or a bool mask of length t - 1. Indices are 0-based.

    This face loops over vertices in Python: clear, and fine for small experiments; write
    ``dense`` instead when speed matters.
    """

    def __init__(self, fn: Callable[[Tensor], Tensor] | None = None):
        super().__init__()
        self.fn = fn

    def neighbours(self, V: Tensor) -> Tensor:
        if self.fn is None:
            raise NotImplementedError("override neighbours(V) or pass fn")
        return self.fn(V)

    def dense(self, v: Vertices) -> Tensor:
        B, M = v.time.shape
        T = v.num_new
        out = torch.zeros(B, T, M, dtype=torch.bool, device=v.obs.device)
        for b in range(B):
            for q in range(T):
                col, t = M - T + q, int(v.time[b, M - T + q])
                first = col - t  # the episode's vertices are the contiguous columns first..col
                idx = self._as_indices(self.neighbours(v.obs[b, first:col + 1]), t)
                out[b, q, first + idx] = True
        return out

    def _as_indices(self, n, t: int) -> Tensor:
        if isinstance(n, tuple):  # torch.where / nonzero(as_tuple=True)
            if len(n) != 1:
                raise ValueError(f"{type(self).__name__}: neighbours returned a torch.where result with {len(n)} "
                                 "index tensors (a mask of more than one dimension); reduce the mask to one per "
                                 "earlier vertex first, e.g. mask.any(dim=1)")
            n = n[0]
        n = torch.as_tensor(n)
        if n.is_floating_point() or n.is_complex():
            raise ValueError(f"{type(self).__name__}: neighbour indices must be integers; got dtype {n.dtype}")
        if n.dtype == torch.bool:
            if n.shape != (t,):
                raise ValueError(f"{type(self).__name__}: a bool neighbour mask must have length t-1 = {t}; got {tuple(n.shape)}")
            n = n.nonzero(as_tuple=True)[0]
        n = n.long().reshape(-1)
        if n.numel() and (n.min() < 0 or n.max() >= t):
            raise ValueError(f"{type(self).__name__}: neighbour indices must lie in [0, {t}) (the past of "
                             f"vertex {t}); got {n.tolist()}")
        return n


class UnionPrior(Prior):
    """Eq. (4): the union of several priors' neighbourhoods (write ``p1 | p2``).

    Hand-written priors give hard edges; a learned prior gives straight-through weights. An
    edge that some hard prior already supplies has weight 1 and passes no gradient to the
    learned prior (its choice there changes nothing); elsewhere the union keeps the learned
    weight (the largest, if several learned priors are united).
    """

    def __init__(self, priors: Sequence[Prior]):
        super().__init__()
        self.priors = nn.ModuleList(priors)

    @property
    def sparse_native(self) -> bool:  # type: ignore[override]
        return all(p.sparse_native for p in self.priors)

    @property
    def noisy(self) -> bool:  # type: ignore[override]
        return any(p.noisy for p in self.priors)

    def dense(self, v: Vertices) -> Tensor:
        masks = [p.dense(v) for p in self.priors]
        hard = [m for m in masks if m.dtype == torch.bool]
        soft = [m for m in masks if m.dtype != torch.bool]
        out = hard[0] if hard else None
        for m in hard[1:]:
            out = out | m
        if not soft:
            return out
        w = torch.stack(soft).amax(dim=0)  # ties share the gradient evenly, as scatter amax does
        return w if out is None else torch.where(out, torch.ones_like(w), w)

    def sparse(self, v: Vertices) -> Edges:
        parts = [p.sparse(v) for p in self.priors]
        B, M = v.time.shape
        T = v.num_new
        cat = lambda name: torch.cat([getattr(e, name) for e in parts])  # noqa: E731
        ids, inverse = torch.unique((cat("batch") * T + cat("query")) * M + cat("key"), return_inverse=True)
        b, rest = ids // (T * M), ids % (T * M)
        weight = None
        if any(e.weight is not None for e in parts):
            is_soft = torch.cat([torch.full((len(e),), e.weight is not None, device=v.obs.device) for e in parts])
            w = torch.cat([e.weight for e in parts if e.weight is not None])
            hard = torch.zeros(len(ids), dtype=torch.bool, device=v.obs.device)
            hard[inverse[~is_soft]] = True
            # -inf start: scatter_reduce's backward shares the gradient with the starting value
            # when they tie, even with include_self=False (torch 2.13); -inf never ties.
            soft = w.new_full((len(ids),), float("-inf"))
            soft = soft.scatter_reduce(0, inverse[is_soft], w, reduce="amax", include_self=False)
            weight = torch.where(hard, torch.ones_like(soft), soft)
        return Edges(b, rest // M, rest % M, weight)
