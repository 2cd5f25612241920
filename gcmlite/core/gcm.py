"""Graph Convolutional Memory: Algorithm 1 of the paper as a ``torch.nn.Module``.

    (b_t, m_t) = M(o_t, m_{t-1})                                          (1)

Per new observation: insert it as a vertex, add edges from its neighbourhood N(o_t) (the
union of the priors), run an l-layer 1-GNN, and read the belief at the new vertex,
b_t = z_t^l.

The call shape is the same for acting and training, close to ``nn.LSTM(batch_first=True)``::

    y, state = gcm(x, state, start)     # x (B, T, F) -> y (B, T, hidden_size)

``state=None`` starts every row afresh; ``start`` (B, T) bool marks the first step of a new
episode, so one call may span episode boundaries. T = 1 with the state carried along is
acting; a segment on top of a stored state, or whole episodes with ``state=None``, is the
parallel pass used for training. One code path serves all three, because the graph is causal:
the embeddings of the stored vertices are final, so layer h of every new vertex can be
computed at once from layer h - 1 of the stored and new vertices.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from .checks import check_segment
from .graph import Edges, GraphState, Room, Shifts, Vertices, build_vertices
from .layers import GraphConv, check_aggregation
from .learned import LearnedPrior
from .priors import (DensePrior, EmptyPrior, IdentityPrior, LatentPrior, Prior, SpatialPrior, TemporalPrior,
                     UnionPrior, dense_to_edges)

__all__ = ["GCM", "SPARSE_FROM"]

#: With form="auto", a prior whose sparse face is native switches to the sparse GNN once a
#: dense neighbourhood matrix would have this many entries or more (B * T * M). Measured by
#: ``python -m gcmlite.bench`` (the dense/sparse crossover); see the README.
SPARSE_FROM = 2_500

FORMS = ("auto", "dense", "sparse", "shifted")


class GCM(nn.Module):
    """Graph convolutional memory.

    Args:
        input_size: the observation size F (``|o|`` in the paper).
        hidden_size: ``|z|``, the width of every graph layer; the belief has this size.
        prior: a :class:`~gcmlite.core.priors.Prior` (combine several with ``|``); the default is
            the temporal prior {t-1}.
        num_layers: l, the number of layers of the GNN (2 in the paper).
        num_graph_layers: how many of them are graph layers; the rest are fully connected
            (``tanh(W z + b)``). ``num_layers=2, num_graph_layers=1`` is the paper's FlatLocal
            GCM; with a spatial prior of larger radius it is FlatGlobal. Default: all.
        aggregation: ``"sum"``, ``"mean"`` or ``"max"`` (sum for cartpole and concentration,
            mean for navigation in the paper).
        form: how neighbourhoods reach the GNN: ``"dense"`` (masked matmul), ``"sparse"``
            (edge list), ``"shifted"`` (fixed look-backs: temporal and empty priors) or ``"auto"``:
            shifted where the prior has that face, else sparse for priors with a native sparse
            face once B * T * M >= SPARSE_FROM, else dense. Same numbers whichever is used.
        max_vertices: optional bound on an episode's length; going past it raises an error
            rather than silently forgetting. None: unbounded.
    """

    def __init__(self, input_size: int, hidden_size: int, prior: Prior | None = None, num_layers: int = 2,
                 num_graph_layers: int | None = None, aggregation: str = "sum", form: str = "auto",
                 max_vertices: int | None = None):
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"GCM needs num_layers >= 1; got {num_layers}")
        num_graph_layers = num_layers if num_graph_layers is None else num_graph_layers
        if not 1 <= num_graph_layers <= num_layers:
            raise ValueError(f"num_graph_layers must be in [1, num_layers={num_layers}]; got {num_graph_layers}")
        if form not in FORMS:
            raise ValueError(f"unknown form {form!r}; choose one of {FORMS}")
        check_aggregation(aggregation)
        self.input_size, self.hidden_size = input_size, hidden_size
        self.prior = TemporalPrior((1,)) if prior is None else prior
        if not isinstance(self.prior, Prior):
            raise TypeError(f"prior must be a gcmlite Prior; got {type(self.prior).__name__}")
        if max_vertices is not None and (not isinstance(max_vertices, int) or max_vertices < 1):
            raise ValueError(f"max_vertices must be a positive integer or None; got {max_vertices!r}")
        self.form, self.max_vertices = form, max_vertices
        sizes = [input_size] + [hidden_size] * num_layers
        self.graph_layers = nn.ModuleList(
            GraphConv(sizes[h], sizes[h + 1], aggregation) for h in range(num_graph_layers))
        self.dense_layers = nn.ModuleList(
            nn.Linear(sizes[h], sizes[h + 1]) for h in range(num_graph_layers, num_layers))

    # -- state -------------------------------------------------------------------------------
    def initial_state(self, batch_size: int, device=None, dtype=None, generator: torch.Generator | None = None) -> GraphState:
        """An empty memory for ``batch_size`` rows. If the prior draws random edges (the learned
        prior), each row gets a random noise seed from ``generator`` (default: torch's global
        generator, so ``torch.manual_seed`` fixes it); otherwise no random number is drawn and
        the seeds are 0, so adding a GCM to a program does not change its other random numbers."""
        p = self.graph_layers[0].root.weight
        device, dtype = device or p.device, dtype or p.dtype
        z = tuple(torch.zeros(batch_size, 0, f, device=device, dtype=dtype) for f in self._layer_inputs())
        if self.prior.noisy:
            seed = torch.randint(0, 2**31 - 1, (batch_size,), generator=generator).to(device)
        else:
            seed = torch.zeros(batch_size, dtype=torch.long, device=device)
        zeros = torch.zeros(batch_size, dtype=torch.long, device=device)
        return GraphState(z, zeros, seed, zeros.clone())

    # -- forward -----------------------------------------------------------------------------
    def forward(self, x: Tensor, state: GraphState | None = None, start: Tensor | None = None) -> tuple[Tensor, GraphState]:
        """x (B, T, F), state from a previous call or None, start (B, T) bool or None.
        Returns beliefs (B, T, hidden_size) and the memory after the last step."""
        state, start = self._check(x, state, start)
        if x.shape[0] == 0:  # an empty batch, as nn.LSTM allows: nothing to compute
            return x.new_zeros(0, x.shape[1], self.hidden_size), state
        # With autograd off (acting), the new columns are written into the state's room;
        # otherwise the stored and new columns are concatenated.
        room = Room.after(state, x.shape[1])
        N = state.num_slots

        def stored_then_new(h_index: int, new: Tensor) -> Tensor:  # (B, N + T, F_h)
            if room is not None:
                return room[0].write(h_index, room[1], new, N)
            stored = state.z[h_index]
            return torch.cat([stored, new], dim=1) if stored.shape[1] else new

        keys = stored_then_new(0, x)
        v, begun = build_vertices(state, x, start, obs=keys)
        neighbours = self.neighbourhoods(v)
        h, cache = x, []
        fused = isinstance(neighbours, Shifts)
        for h_index, layer in enumerate(self.graph_layers):
            if h_index:
                keys = stored_then_new(h_index, h)
            cache.append(keys)
            # (B, T, hidden); the fused path gets the stored columns as they are, not sliced from keys
            stored = (keys[:, :N] if room is not None else state.z[h_index]) if fused and layer.fusable else None
            h = layer(h, keys, neighbours, stored=stored)
        for layer in self.dense_layers:
            h = torch.tanh(layer(h))
        return h, self._next_state(state, cache, v, begun, room)

    def neighbourhoods(self, v: Vertices) -> Tensor | Edges | Shifts:
        """The neighbourhoods of the new vertices in the form the GNN will use (see ``form``)."""
        B, M = v.obs.shape[:2]
        form = self.form
        if form == "auto":
            if hasattr(self.prior, "shifts"):
                form = "shifted"
            else:
                form = "sparse" if self.prior.sparse_native and B * v.num_new * M >= SPARSE_FROM else "dense"
        neighbours = self.prior(v, form)
        if not causal_by_construction(self.prior):
            check_causal(neighbours, v, type(self.prior).__name__)
        return neighbours

    @torch.no_grad()
    def edges(self, x: Tensor, state: GraphState | None = None, start: Tensor | None = None) -> Edges:
        """The edges the priors give the new vertices of ``x``, in episode steps:
        ``query`` and ``key`` are 0-based steps t and i within the episode (edge i -> t), and
        ``episode`` says which episode of the call each edge belongs to (0: the one the state
        holds, or the first; k: the k-th begun within ``x``). These are exactly the edges
        ``forward`` uses on the same input and state."""
        state, start = self._check(x, state, start)
        v, _ = build_vertices(state, x, start)
        e = self.neighbourhoods(v)
        if isinstance(e, Shifts):
            e = self.prior.sparse(v)
        e = e if isinstance(e, Edges) else dense_to_edges(e)
        if e.weight is not None:
            keep = e.weight != 0
            e = Edges(e.batch[keep], e.query[keep], e.key[keep], None)
        T = v.num_new
        M = v.num_columns
        q_col = M - T + e.query
        return Edges(e.batch, v.time[e.batch, q_col], v.time[e.batch, e.key], None, v.episode[e.batch, q_col])

    def _next_state(self, state: GraphState, cache: list[Tensor], v: Vertices, begun: Tensor | None,
                    room: tuple[Room, int] | None) -> GraphState:
        length = v.new_time[:, -1] + 1  # (B,): each row keeps only its latest episode
        # From an empty memory with no start inside the segment, every row holds one episode
        # of T steps: the length is known without reading it back from the tensor.
        keep = v.num_new if v.whole_episodes else int(length.max())
        if self.max_vertices is not None and keep > self.max_vertices:
            raise ValueError(f"an episode reached {keep} vertices, more than max_vertices="
                             f"{self.max_vertices}; raise the bound or end episodes sooner")
        z = tuple(c[:, c.shape[1] - keep:] for c in cache)
        out = GraphState(z, length, state.seed, state.episode if begun is None else state.episode + begun)
        if room is not None:  # the columns are written: commit them, and step on from here
            room[0].end = room[1] + v.num_new
            out._room = (room[0], room[0].end)
        return out

    def _check(self, x: Tensor, state: GraphState | None, start: Tensor | None) -> tuple[GraphState, Tensor | None]:
        """The state to step from and the start flags, checked; start stays None when not
        given (no episode begins inside the segment), which spares the work of reading flags."""
        flags = check_segment("GCM", x, self.input_size, start, self.graph_layers[0].root.weight.dtype)
        start = None if start is None else flags
        B = x.shape[0]
        if state is None:  # every row begins a new episode, in an empty memory
            return self.initial_state(B, x.device, x.dtype), start
        if not isinstance(state, GraphState):
            raise TypeError(f"GCM's state must be a GraphState (from a previous call or initial_state); "
                            f"got {type(state).__name__}")
        if state.batch_size != B:
            raise ValueError(f"state holds {state.batch_size} rows but x has {B}")
        if len(state.z) != len(self.graph_layers):
            raise ValueError(f"state does not belong to this GCM: it holds inputs of {len(state.z)} graph layers, "
                             f"this GCM has {len(self.graph_layers)}")
        for h, (z, size) in enumerate(zip(state.z, self._layer_inputs())):
            if z.shape[-1] != size:
                raise ValueError(f"state does not belong to this GCM: its inputs of graph layer {h} have "
                                 f"{z.shape[-1]} features, this GCM's layer {h} expects {size}")
        return state, start

    def _layer_inputs(self) -> list[int]:
        """The input size of each graph layer: ``|o|``, then ``|z|``."""
        return [self.input_size] + [self.hidden_size] * (len(self.graph_layers) - 1)


#: The priors whose every face is causal by construction: masked by ``Vertices.candidates``, or
#: look-backs that stay within the episode. (The learned prior's draws are over the candidates
#: alone: -inf logits elsewhere, and its weights are exactly 0 there in value.) Their own
#: classes only: a subclass may override a face.
CAUSAL_PRIORS = (EmptyPrior, DensePrior, TemporalPrior, SpatialPrior, LatentPrior, IdentityPrior, LearnedPrior)


def causal_by_construction(prior: Prior) -> bool:
    """Whether GCM may skip :func:`check_causal` for ``prior`` (on a long episode the check
    reads a (B, T, M) mask, as much work as the prior's own)."""
    if type(prior) is UnionPrior:
        return all(causal_by_construction(p) for p in prior.priors)
    return type(prior) in CAUSAL_PRIORS


def check_causal(neighbours: Tensor | Edges | Shifts, v: Vertices, name: str) -> None:
    """Refuse edges outside each new vertex's past within its episode (self-edges allowed)."""
    T, M = v.num_new, v.num_columns
    if isinstance(neighbours, Shifts):  # a look-back of c is in the episode when t >= c
        if any(c < 1 for c in neighbours.offsets):
            bad = True
        else:
            c = torch.tensor(neighbours.offsets, device=v.obs.device)
            bad = (neighbours.valid & (v.new_time[:, :, None] < c)).any()
    elif isinstance(neighbours, Edges):
        q_col = M - T + neighbours.query
        ep_key = v.episode[neighbours.batch, neighbours.key]
        bad = (neighbours.key > q_col) | (ep_key < 0) | (ep_key != v.episode[neighbours.batch, q_col])
        if neighbours.weight is not None:
            bad &= neighbours.weight != 0
        bad = bad.any()
    else:
        if neighbours.shape != (v.obs.shape[0], T, M):
            raise ValueError(f"{name} returned a neighbourhood of shape {tuple(neighbours.shape)}; expected {(v.obs.shape[0], T, M)}")
        bad = ((neighbours != 0) & ~v.candidates(self_edges=True)).any()
    if bad:
        raise ValueError(f"{name} proposed an edge from a vertex that is not in the new vertex's past "
                         "(a later vertex or another episode); priors may only link to earlier vertices")
