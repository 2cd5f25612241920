"""The memory graph: its state between calls, and the view of it that priors read.

GCM's memory is a directed graph over the observations of the current episode. Algorithm 1
of the paper inserts the new observation as a vertex, links it to its neighbourhood and runs
a GNN:

    V_t = V_{t-1} \\cup \\{o_t\\}, \\qquad E_t = E_{t-1} \\cup \\{(o_t, o_i) \\mid i \\in N(o_t)\\}

Edges only ever point from a past vertex to the newly inserted one, and a vertex's
neighbourhood is fixed when it is inserted. So the layer-h embedding z_i^h of a past vertex
never changes after time i, and the state only has to remember, for each past vertex, the
inputs of every graph layer. That is all :class:`GraphState` holds.

Layout. Past vertices are stored right-aligned: row b's current episode occupies the last
``length[b]`` columns of each tensor, and the columns before them are empty slots. Appending
a segment is then a concatenation along time for every row at once, and ending an episode
is just a shorter ``length``.

Edges are not stored in the state: a vertex's edges are only read when it is inserted, so
keeping them would make the state grow with ``|E|`` (quadratically for a dense prior) and buy
nothing. :meth:`gcmlite.GCM.edges` recomputes them exactly, the learned prior included,
because its noise is a function of (episode, step), not of a running random stream.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

__all__ = ["GraphState", "Room", "Vertices", "Edges", "Shifts", "build_vertices", "row_range"]


@dataclass
class GraphState:
    """The memory m_t of Eq. (1), batched over B environments.

    Attributes:
        z: one tensor per graph layer h, ``z[h]`` of shape (B, N, F_h): the input z^h of
            graph layer h for each stored vertex. ``z[0]`` holds the observations themselves.
        length: (B,) int64, how many trailing columns belong to the current episode.
        seed: (B,) int64, the noise seed of the row (used by the learned prior only).
        episode: (B,) int64, how many episodes the row has begun; with ``seed`` it names the
            current episode, so replaying it reproduces the learned prior's edges.

    A plain structure of tensors: index it by rows, detach it, move it, store it.

    A state returned by a call with autograd off may sit in a :class:`Room`, preallocated
    columns that the next step writes into instead of copying the memory; that is invisible
    to its user (``z`` are exactly the stored columns, and nothing writes over them).
    """

    z: tuple[Tensor, ...]
    length: Tensor
    seed: Tensor
    episode: Tensor
    _room = None  # (Room, column after this state's last one), or None; not a field

    def __getstate__(self) -> dict:
        """Pickle (torch.save) only the state's own columns, never its room's spare ones."""
        z = tuple(t.clone() for t in self.z) if self._room is not None else self.z
        return {"z": z, "length": self.length, "seed": self.seed, "episode": self.episode}

    @property
    def batch_size(self) -> int:
        return self.length.shape[0]

    @property
    def num_slots(self) -> int:
        """N, the number of stored columns (some may be empty slots)."""
        return self.z[0].shape[1]

    def __getitem__(self, rows) -> "GraphState":
        """Select rows (environments): ``state[idx]`` with an int, int tensor, slice or mask."""
        if isinstance(rows, int):
            rows = slice(*row_range(rows, self.batch_size))
        out = GraphState(tuple(z[rows] for z in self.z), self.length[rows], self.seed[rows], self.episode[rows])
        return out.trimmed()

    def __iter__(self):
        raise TypeError(NOT_A_TUPLE.format(type(self).__name__))

    def detach(self) -> "GraphState":
        return self.apply(Tensor.detach)

    def to(self, *args, **kwargs) -> "GraphState":
        """Move or cast like ``Tensor.to``; integer fields keep their dtype."""
        z = tuple(t.to(*args, **kwargs) for t in self.z)
        dev = z[0].device
        return GraphState(z, self.length.to(dev), self.seed.to(dev), self.episode.to(dev))

    def apply(self, fn) -> "GraphState":
        """A new state with ``fn`` applied to every tensor (e.g. ``Tensor.clone``)."""
        return GraphState(tuple(fn(t) for t in self.z), fn(self.length), fn(self.seed), fn(self.episode))

    def trimmed(self) -> "GraphState":
        """Drop leading columns that are empty in every row."""
        keep = int(self.length.max()) if self.length.numel() else 0
        if keep == self.num_slots:
            return self
        return GraphState(tuple(z[:, z.shape[1] - keep:] for z in self.z), self.length, self.seed, self.episode)

    @staticmethod
    def concat(states: list["GraphState"]) -> "GraphState":
        """Stack rows of several states (the inverse of indexing), padding on the left."""
        n = max(s.num_slots for s in states)

        def pad(z: Tensor) -> Tensor:
            return torch.nn.functional.pad(z, (0, 0, n - z.shape[1], 0))

        z = tuple(torch.cat([pad(s.z[h]) for s in states]) for h in range(len(states[0].z)))
        cat = lambda name: torch.cat([getattr(s, name) for s in states])  # noqa: E731
        return GraphState(z, cat("length"), cat("seed"), cat("episode"))


class Room:
    """Preallocated columns in which a run of acting steps writes its new vertices in place.

    One buffer (B, capacity, F_h) per graph layer; columns [0, end) are written, and every
    state in the room is a view of some columns before ``end``. A step from the state that
    ends at ``end`` writes the next columns and moves ``end`` on; a step from any other state
    (an older one, or a branch) gets a room of its own, so no state ever changes after it is
    returned. When the buffers are full, the live columns move to a room twice their size:
    appending costs O(1) per step, amortised, instead of a copy of the whole memory.
    """

    MIN_CAPACITY = 16

    def __init__(self, state: GraphState, new: int):
        N = state.num_slots
        capacity = max(2 * (N + new), self.MIN_CAPACITY)
        self.buffers = tuple(z.new_empty(z.shape[0], capacity, z.shape[2]) for z in state.z)
        for buffer, z in zip(self.buffers, state.z):
            buffer[:, :N] = z
        self.end = N
        self.inference = torch.is_inference_mode_enabled()  # then the buffers are inference tensors

    @property
    def capacity(self) -> int:
        return self.buffers[0].shape[1]

    @staticmethod
    def after(state: GraphState, new: int) -> tuple["Room", int] | None:
        """(room, end): where the ``new`` columns after ``state`` go, written from column
        ``end`` on; None when autograd is on, since a tensor it saved could be written over
        (the caller then concatenates, as it would without rooms), and for a segment longer
        than the memory it extends, for which concatenating is as cheap."""
        if torch.is_grad_enabled():
            return None
        if state._room is None and new > state.num_slots:
            return None  # a long segment on a short memory: concatenating copies at most 2 T columns
        if state._room is not None:
            room, end = state._room
            if room.end == end and end + new <= room.capacity and (torch.is_inference_mode_enabled() or not room.inference):
                return room, end
        room = Room(state, new)
        return room, room.end

    def write(self, layer: int, end: int, new: Tensor, stored: int) -> Tensor:
        """Write ``new`` (B, T, F) after column ``end`` of a layer's buffer; return the ``stored``
        columns before it and the new ones, (B, stored + T, F), as a view."""
        T = new.shape[1]
        self.buffers[layer][:, end:end + T] = new
        return self.buffers[layer][:, end - stored:end + T]


NOT_A_TUPLE = ("a {} is not a tuple of tensors (as nn.LSTM's (h, c) is) and cannot be iterated; "
               "use state.detach(), state.to(...) or state[rows]")


def row_range(row: int, batch_size: int) -> tuple[int, int]:
    """(start, stop) of row ``row`` (negative counts from the end); IndexError past the rows."""
    if not -batch_size <= row < batch_size:
        raise IndexError(f"row {row} of a state with {batch_size} rows")
    row %= batch_size
    return row, row + 1


# A state is meant to be stored: torch.load's default (weights_only=True) may rebuild it.
torch.serialization.add_safe_globals([GraphState])


@dataclass
class Edges:
    """A sparse neighbourhood: edge e runs from key column ``key[e]`` to new vertex ``query[e]``
    of row ``batch[e]``. ``weight`` is None for plain 0/1 edges, or a float tensor (E,) for the
    learned prior's straight-through weights (exactly 1 in the forward pass where selected)."""

    batch: Tensor
    query: Tensor
    key: Tensor
    weight: Tensor | None = None
    episode: Tensor | None = None  #: set by GCM.edges: which episode of the segment (0, 1, ...)

    def __len__(self) -> int:
        return self.batch.shape[0]


@dataclass
class Shifts:
    """Neighbourhoods at fixed look-backs, the natural form of the temporal prior: the t-th new
    vertex links to the vertex ``offsets[j]`` columns before it wherever ``valid[b, t, j]``.
    Aggregating is then a sum of shifted copies of the keys, with no gather or scatter."""

    offsets: tuple[int, ...]
    valid: Tensor  # (B, T, C) bool
    #: True when every look-back that lands on a column of the call is a neighbour (one
    #: episode, from an empty memory, with no start inside it): valid[b, t, j] is exactly
    #: t >= offsets[j], and a sum needs no weights at all.
    full: bool = False
    _weights: dict = field(default_factory=dict, repr=False, compare=False)

    def weights(self, aggregation: str, dtype) -> Tensor | None:
        """The weight (B, T, C) of each look-back in a sum or mean: 0 where it is not a
        neighbour, 1 (sum) or 1 / degree (mean) where it is; None for a sum over ``full``
        look-backs (every weight is 1). Made once per call of the memory, however many graph
        layers read it."""
        if self.full and aggregation == "sum":
            return None
        key = (aggregation, dtype)
        if key not in self._weights:
            w = self.valid.to(dtype)
            if aggregation == "mean":
                w = w / w.sum(dim=2, keepdim=True).clamp(min=1)
            self._weights[key] = w
        return self._weights[key]


class Vertices:
    """What a prior sees: every vertex the new ones may link to, and the new ones themselves.

    Columns are the N stored slots of the state followed by the T new vertices, M = N + T.

    Attributes:
        obs: (B, M, F) observations (z^0) of every column.
        time: (B, M) int64, the step of each vertex within its episode (0 = first), -1 in
            empty slots.
        episode: (B, M) int64, an episode label per column (-1 in empty slots). Edges never
            join columns with different labels.
        num_new: T; the last T columns are the new vertices whose neighbourhoods are formed.
        row_seed, row_episode: (B,) the state's noise seed and episode count of each row.
        whole_episodes: True when every row is one episode from its first step: an empty
            memory and no ``start`` flags. Then the steps within it, and every look-back,
            are known without reading a tensor.

    ``time`` and ``episode`` cover all M columns, so :func:`build_vertices` computes them only
    when a prior first reads them; ``new_time``, all the temporal prior needs, costs O(B T)
    however long the episode, which keeps an acting step's cost flat.
    """

    def __init__(self, obs: Tensor, time: Tensor | None, episode: Tensor | None, num_new: int,
                 row_seed: Tensor, row_episode: Tensor):
        self.obs, self.num_new, self.row_seed, self.row_episode = obs, num_new, row_seed, row_episode
        self._time, self._episode = time, episode
        self._new_time = None
        self._layout = None  # (stored length (B,), starts (B, T) or None) to lay out time and episode from
        self._candidates: dict[bool, Tensor] = {}  # see candidates()

    @property
    def whole_episodes(self) -> bool:
        return self._layout is not None and self._layout[1] is None and self.num_columns == self.num_new

    @property
    def time(self) -> Tensor:
        if self._time is None:
            length, start = self._layout
            if start is None:
                start = torch.zeros(length.shape[0], self.num_new, dtype=torch.bool, device=length.device)
            self._time, self._episode = _layout(self.num_columns - self.num_new, length, start)
        return self._time

    @property
    def episode(self) -> Tensor:
        if self._episode is None:
            self.time  # noqa: B018 - lays out both
        return self._episode

    @property
    def new_time(self) -> Tensor:
        """(B, T) int64, the step within its episode of each new vertex."""
        if self._new_time is None:
            if self._time is not None or self._layout is None:
                self._new_time = self.time[:, -self.num_new:]
            else:
                length, start = self._layout
                T = self.num_new
                if T == 1:  # an acting step: 0 at an episode's start, else the steps stored
                    self._new_time = length[:, None] if start is None else torch.where(start, 0, length[:, None])
                    return self._new_time
                steps = torch.arange(T, device=length.device)
                if start is None:  # the stored episode goes on: its length, then one more per step
                    self._new_time = length[:, None] + steps
                else:  # steps since the last start; before any, the stored length is its -start
                    self._new_time = steps - torch.cummax(torch.where(start, steps, -length[:, None]), dim=1).values
        return self._new_time

    @property
    def new_seed(self) -> Tensor:
        """(B, T) int64, a noise seed naming each new column's episode (for the learned prior):
        a row's k-th new episode is its (row_episode + k)-th overall."""
        new = self.episode[:, self.num_columns - self.num_new:]
        return mix_seed(self.row_seed[:, None], self.row_episode[:, None] + new.clamp(min=0))

    @property
    def num_columns(self) -> int:
        return self.obs.shape[1]

    @property
    def new_obs(self) -> Tensor:
        return self.obs[:, -self.num_new:]  # (B, T, F)

    def query_columns(self) -> Tensor:
        return torch.arange(self.num_columns - self.num_new, self.num_columns, device=self.obs.device)

    def candidates(self, self_edges: bool = False) -> Tensor:
        """(B, T, M) bool: the causal past of each new vertex within its own episode,
        i.e. the vertices i with 0 <= i < t of the paper's table (and i = t if asked).

        Made once per Vertices and shared by every prior that asks (a union of priors and the
        causality check all read it): treat it as read-only."""
        self_edges = bool(self_edges)
        if self_edges not in self._candidates:
            self._candidates[self_edges] = self._causal_mask(self_edges)
        return self._candidates[self_edges]

    def _causal_mask(self, self_edges: bool) -> Tensor:
        q = self.query_columns()
        same = self.episode[:, -self.num_new:, None] == self.episode[:, None, :]  # (B, T, M)
        valid = (self.episode >= 0)[:, None, :]
        cols = torch.arange(self.num_columns, device=self.obs.device)
        before = cols[None, :] <= q[:, None] if self_edges else cols[None, :] < q[:, None]  # (T, M)
        return same & valid & before[None]


def build_vertices(state: GraphState, x: Tensor, start: Tensor | None, obs: Tensor | None = None) -> tuple[Vertices, Tensor | None]:
    """Lay the new segment ``x`` (B, T, F) after the stored vertices of ``state``.

    ``start`` (B, T) bool marks steps that begin a new episode (None: none does); ``obs`` is
    the stored and new observations (B, N + T, F) if the caller already has them (otherwise
    they are concatenated here). Returns the Vertices view and the (B,) number of episodes
    begun within the segment (None when ``start`` is None: no episode begins).
    """
    if obs is None:
        obs = torch.cat([state.z[0], x], dim=1)  # (B, M, F)
    v = Vertices(obs, None, None, x.shape[1], state.seed, state.episode)
    if start is None:
        v._layout = (state.length, None)
        return v, None
    # A start on an empty row begins the episode the row was already waiting for: it does not
    # count as another one, so gcm(x) and gcm(x, gcm.initial_state(B)) number episodes alike.
    if start.shape[1] == 1:  # an acting step: one operation instead of a copy and a write
        start = start & (state.length > 0)[:, None]
    else:
        start = start.clone()
        start[:, 0] &= state.length > 0
    v._layout = (state.length, start)
    return v, start.sum(dim=1)


def _layout(N: int, length: Tensor, start: Tensor) -> tuple[Tensor, Tensor]:
    """(time, episode), each (B, N + T), of N stored slots (the last ``length`` of them the
    stored episode) followed by T new vertices with episode starts ``start`` (B, T)."""
    B, T = start.shape
    device = start.device
    cols = torch.arange(N + T, device=device)
    # Empty slots get episode label -1; the stored episode is 0; each start opens 1, 2, ...
    stored_valid = cols[None, :N] >= (N - length)[:, None]  # (B, N)
    starts = torch.cumsum(start.long(), dim=1)  # (B, T)
    episode = torch.cat([torch.where(stored_valid, 0, -1), starts], dim=1)  # (B, M)
    # The step within an episode counts from the column where the episode began.
    first_stored = (N - length)[:, None].expand(B, N + T)
    begin = torch.where(start, cols[None, N:], -1)  # (B, T): column of each start
    begin = torch.cat([torch.full((B, N), -1, device=device, dtype=torch.long), begin], dim=1)
    begin = torch.maximum(torch.cummax(begin, dim=1).values, first_stored)
    time = torch.where(episode >= 0, cols[None, :] - begin, -1)
    return time, episode


def mix_seed(seed: Tensor, n: Tensor) -> Tensor:
    """A new 31-bit seed from a row seed and an episode number (both int64 tensors)."""
    return hash32(seed * 0x9E37 + hash32(n)) & 0x7FFFFFFF


def hash32(x: Tensor) -> Tensor:
    """A 32-bit integer hash (two xor-shift-multiply rounds), elementwise on int64 tensors;
    values are kept below 2^32 so that no product overflows int64."""
    x = x & 0xFFFFFFFF
    x = ((x >> 16) ^ x) * 0x45D9F3B & 0xFFFFFFFF
    x = ((x >> 16) ^ x) * 0x45D9F3B & 0xFFFFFFFF
    return (x >> 16) ^ x
