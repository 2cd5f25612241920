"""The memory models GCM is compared with in the paper, with GCM's call shape.

Section 3 of the paper compares GCM with an MLP (no memory, the lower bound), an LSTM, a
GRU-gated transformer-XL (GTrXL) and a differentiable neural computer (DNC). Each memory is
an MLP followed by the memory proper, and each is sized by one number |z| = ``hidden_size``,
whose meaning the paper tabulates:

    =====  ======================================================
    MLP    the layer size
    LSTM   the size of the hidden and cell states (GRU: of the hidden state)
    GTrXL  the size of the attention head and of the position-wise MLP
    DNC    the controller LSTM size, the word width and the number of memory cells
    =====  ======================================================

The GRU is not among the paper's models; it is here because it is the usual cheap recurrent
baseline of PPO and costs one class.

Every model is called like :class:`gcmlite.GCM`::

    y, state = model(x, state, start)    # x (B, T, F) -> y (B, T, hidden_size)

``state=None`` starts every row in an empty memory; ``start`` (B, T) bool marks the first
step of a new episode, where that row's memory is emptied, so one call may span episode
boundaries. A T = 1 call carrying the state (acting) and one call over a segment on top of a
saved state (training) give the same outputs. Every state is a plain dataclass of tensors
whose first dimension is the row, and every model's empty memory is all zeros (False for
masks), so emptying rows is the same operation for all of them (:meth:`MemoryState.reset`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
from torch import Tensor, nn

from .checks import check_segment
from .graph import NOT_A_TUPLE, row_range
from .learned import positional_encoding

__all__ = ["MLP", "LSTM", "GRU", "GTrXL", "DNC", "MemoryState", "MLPState", "LSTMState", "GRUState",
           "GTrXLState", "DNCState", "GRUGate", "RelativeAttention", "check_input", "count_parameters",
           "content_weighting", "allocation_weighting"]


def count_parameters(module: nn.Module) -> int:
    """The number of trainable parameters of ``module`` (those with ``requires_grad``)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


# -- states ------------------------------------------------------------------------------------

@dataclass
class MemoryState:
    """Base of the baselines' states: every field is a tensor whose first dimension is the row.

    Index it by rows (``state[idx]`` with an int, an int tensor, a slice or a bool mask),
    stack rows back with :meth:`concat`, detach it, move it.
    """

    def tensors(self) -> list[Tensor]:
        return [getattr(self, f.name) for f in fields(self)]

    @property
    def batch_size(self) -> int:
        return self.tensors()[0].shape[0]

    def apply(self, fn) -> "MemoryState":
        """A new state of the same type with ``fn`` applied to every tensor."""
        return type(self)(*(fn(t) for t in self.tensors()))

    def __getitem__(self, rows) -> "MemoryState":
        if isinstance(rows, int):
            rows = slice(*row_range(rows, self.batch_size))
        return self.apply(lambda t: t[rows])

    def __iter__(self):
        raise TypeError(NOT_A_TUPLE.format(type(self).__name__))

    def detach(self) -> "MemoryState":
        return self.apply(Tensor.detach)

    def to(self, *args, **kwargs) -> "MemoryState":
        """Move or cast like ``Tensor.to``; non-float fields (masks) keep their dtype."""
        moved = [t.to(*args, **kwargs) if t.is_floating_point() else t for t in self.tensors()]
        device = next(t.device for t in moved if t.is_floating_point())
        return type(self)(*(t if t.is_floating_point() else t.to(device) for t in moved))

    def reset(self, rows: Tensor) -> "MemoryState":
        """The state with the rows where ``rows`` (B,) bool is True emptied (set to zero)."""
        def empty(t: Tensor) -> Tensor:
            return torch.where(rows.view(-1, *[1] * (t.dim() - 1)), torch.zeros_like(t), t)
        return self.apply(empty)

    @staticmethod
    def concat(states: list["MemoryState"]) -> "MemoryState":
        """Stack the rows of several states of one type (the inverse of indexing)."""
        columns = zip(*(s.tensors() for s in states))
        return type(states[0])(*(torch.cat(c) for c in columns))


@dataclass
class MLPState(MemoryState):
    """The MLP remembers nothing; ``empty`` (B, 0) only carries the batch size."""

    empty: Tensor


@dataclass
class LSTMState(MemoryState):
    """h, c: (B, hidden_size) hidden and cell state of the LSTM."""

    h: Tensor
    c: Tensor


@dataclass
class GRUState(MemoryState):
    """h: (B, hidden_size) hidden state of the GRU."""

    h: Tensor


@dataclass
class GTrXLState(MemoryState):
    """memory: (B, L, H) the layer inputs of the last L = memory_length steps, oldest first;
    valid: (B, L) bool, which of those slots belong to the row's current episode."""

    memory: Tensor
    valid: Tensor


@dataclass
class DNCState(MemoryState):
    """The DNC's memory and controller (N cells of width W, R read heads, controller size H).

    Attributes:
        memory: (B, N, W) the memory matrix M.
        usage: (B, N) usage u of each cell.
        link: (B, N, N) temporal link matrix L; L[i, j] ~ cell i was written right after j.
        precedence: (B, N) precedence weighting p (how much each cell was the last written).
        read_weights: (B, R, N) the read weightings w^r of the last step.
        write_weights: (B, N) the write weighting w^w of the last step.
        read_vectors: (B, R, W) the words r read at the last step.
        h, c: (B, H) the controller LSTM's hidden and cell state.
    """

    memory: Tensor
    usage: Tensor
    link: Tensor
    precedence: Tensor
    read_weights: Tensor
    write_weights: Tensor
    read_vectors: Tensor
    h: Tensor
    c: Tensor


# States are meant to be stored: torch.load's default (weights_only=True) may rebuild them.
torch.serialization.add_safe_globals([MLPState, LSTMState, GRUState, GTrXLState, DNCState])


# -- shared pieces -----------------------------------------------------------------------------

def check_input(model: nn.Module, x: Tensor, state: MemoryState | None,
                start: Tensor | None) -> tuple[MemoryState, Tensor]:
    """Validate a call ``model(x, state, start)`` and fill in its defaults.

    ``model`` needs ``input_size`` and ``initial_state``. Returns the state (the empty memory
    when None) and start ((B, T) bool, all False when None). Raises a ValueError or TypeError
    that names what is wrong.
    """
    name = type(model).__name__
    start = check_segment(name, x, model.input_size, start, next(model.parameters()).dtype)
    B = x.shape[0]
    if state is None:
        return model.initial_state(B, x.device, x.dtype), start
    empty = model.initial_state(1, x.device, x.dtype)
    if type(state) is not type(empty):
        raise ValueError(f"state does not belong to this {name} (got a {type(state).__name__}, "
                         f"expected a {type(empty).__name__})")
    if state.batch_size != B:
        raise ValueError(f"state holds {state.batch_size} rows but x has {B}")
    if any(a.shape[1:] != b.shape[1:] for a, b in zip(state.tensors(), empty.tensors())):
        raise ValueError(f"state does not belong to this {name} (its tensor sizes differ)")
    return state, start


def mlp(input_size: int, hidden_size: int) -> nn.Sequential:
    """The two-layer tanh MLP, tanh(W_2 tanh(W_1 o + b_1) + b_2), both layers hidden_size wide."""
    return nn.Sequential(nn.Linear(input_size, hidden_size), nn.Tanh(),
                         nn.Linear(hidden_size, hidden_size), nn.Tanh())


def placement(module: nn.Module, device, dtype) -> tuple[torch.device, torch.dtype]:
    """``device`` and ``dtype``, defaulting to those of the module's parameters."""
    p = next(module.parameters())
    return device or p.device, dtype or p.dtype


# -- MLP ---------------------------------------------------------------------------------------

class MLP(nn.Module):
    """No memory, the paper's lower bound: a two-layer feed-forward network,

        y_t = \\tanh(W_2 \\tanh(W_1 o_t + b_1) + b_2)

    |z| = ``hidden_size`` is the size of both layers. The state is an empty placeholder so
    that the MLP can stand wherever a memory does.
    """

    def __init__(self, input_size: int, hidden_size: int):
        super().__init__()
        self.input_size, self.hidden_size = input_size, hidden_size
        self.net = mlp(input_size, hidden_size)

    def initial_state(self, batch_size: int, device=None, dtype=None) -> MLPState:
        device, dtype = placement(self, device, dtype)
        return MLPState(torch.zeros(batch_size, 0, device=device, dtype=dtype))

    def forward(self, x: Tensor, state: MLPState | None = None, start: Tensor | None = None) -> tuple[Tensor, MLPState]:
        state, _ = check_input(self, x, state, start)
        return self.net(x), state  # (B, T, H)


# -- LSTM and GRU ------------------------------------------------------------------------------

def run_recurrent(rnn: nn.LSTM | nn.GRU, e: Tensor, state: LSTMState | GRUState,
                  start: Tensor) -> tuple[Tensor, LSTMState | GRUState]:
    """Run ``rnn`` over e (B, T, H) from ``state``, emptying each row's state at its episode starts.

    The time axis is cut at every column where some row begins an episode, and each piece is
    one call of the fused ``rnn``: a segment with no start inside costs a single call.
    """
    T = e.shape[1]
    cuts = [0] + [t for t in torch.nonzero(start.any(dim=0)).flatten().tolist() if t > 0] + [T]
    pieces = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        state = state.reset(start[:, a])
        hx = tuple(h.unsqueeze(0) for h in state.tensors())  # each (1, B, H), as torch wants it
        y, hx = rnn(e[:, a:b], hx if len(hx) > 1 else hx[0])  # (B, b - a, H)
        hx = hx if isinstance(hx, tuple) else (hx,)
        state = type(state)(*(h.squeeze(0) for h in hx))
        pieces.append(y)
    return (torch.cat(pieces, dim=1) if len(pieces) > 1 else pieces[0]), state  # (B, T, H)


class LSTM(nn.Module):
    """An MLP followed by an LSTM (the paper's "MLP followed by an LSTM cell").

        e_t = \\tanh(W_2 \\tanh(W_1 o_t + b_1) + b_2)
        (i, f, g, o) = (\\sigma, \\sigma, \\tanh, \\sigma)(W_e e_t + W_h h_{t-1} + b)
        c_t = f \\odot c_{t-1} + i \\odot g, \\qquad y_t = h_t = o \\odot \\tanh(c_t)

    |z| = ``hidden_size`` is the size of the hidden and cell states. The paper does not say
    how wide its MLP is; here both of its tanh layers are |z| wide too, so that one number
    sizes the model. (h, c) start at zero and return to zero at every episode start.
    """

    def __init__(self, input_size: int, hidden_size: int):
        super().__init__()
        self.input_size, self.hidden_size = input_size, hidden_size
        self.mlp = mlp(input_size, hidden_size)
        self.rnn = nn.LSTM(hidden_size, hidden_size, batch_first=True)

    def initial_state(self, batch_size: int, device=None, dtype=None) -> LSTMState:
        device, dtype = placement(self, device, dtype)
        zeros = torch.zeros(batch_size, self.hidden_size, device=device, dtype=dtype)
        return LSTMState(zeros, zeros.clone())

    def forward(self, x: Tensor, state: LSTMState | None = None, start: Tensor | None = None) -> tuple[Tensor, LSTMState]:
        state, start = check_input(self, x, state, start)
        return run_recurrent(self.rnn, self.mlp(x), state, start)


class GRU(nn.Module):
    """An MLP followed by a GRU.

        e_t = \\tanh(W_2 \\tanh(W_1 o_t + b_1) + b_2)
        r = \\sigma(W_r e_t + U_r h_{t-1} + b_r), \\quad u = \\sigma(W_u e_t + U_u h_{t-1} + b_u)
        n = \\tanh(W_n e_t + b_n + r \\odot (U_n h_{t-1} + c_n))
        y_t = h_t = (1 - u) \\odot n + u \\odot h_{t-1}

    |z| = ``hidden_size`` is the size of the hidden state (and of both MLP layers, as for
    :class:`LSTM`). h starts at zero and returns to zero at every episode start.
    """

    def __init__(self, input_size: int, hidden_size: int):
        super().__init__()
        self.input_size, self.hidden_size = input_size, hidden_size
        self.mlp = mlp(input_size, hidden_size)
        self.rnn = nn.GRU(hidden_size, hidden_size, batch_first=True)

    def initial_state(self, batch_size: int, device=None, dtype=None) -> GRUState:
        device, dtype = placement(self, device, dtype)
        return GRUState(torch.zeros(batch_size, self.hidden_size, device=device, dtype=dtype))

    def forward(self, x: Tensor, state: GRUState | None = None, start: Tensor | None = None) -> tuple[Tensor, GRUState]:
        state, start = check_input(self, x, state, start)
        return run_recurrent(self.rnn, self.mlp(x), state, start)


# -- GTrXL -------------------------------------------------------------------------------------

class GRUGate(nn.Module):
    """The GRU-type gating layer of GTrXL, in place of a residual connection x + y:

        r = \\sigma(W_r y + U_r x), \\qquad z = \\sigma(W_z y + U_z x - b_g)
        \\hat h = \\tanh(W_g y + U_g (r \\odot x)), \\qquad g(x, y) = (1 - z) \\odot x + z \\odot \\hat h

    x is the residual stream, y the sublayer's output. With b_g > 0 the update gate z starts
    near 0, so the layer starts close to the identity on x (Parisotto et al. use b_g = 2).
    """

    def __init__(self, size: int, gate_bias: float = 2.0):
        super().__init__()
        self.from_y = nn.Linear(size, 3 * size, bias=False)  # W_r, W_z, W_g
        self.from_x = nn.Linear(size, 2 * size, bias=False)  # U_r, U_z
        self.from_rx = nn.Linear(size, size, bias=False)  # U_g
        self.gate_bias = nn.Parameter(torch.full((size,), float(gate_bias)))  # b_g

    def forward(self, x: Tensor, y: Tensor) -> Tensor:
        wr, wz, wg = self.from_y(y).chunk(3, dim=-1)
        ur, uz = self.from_x(x).chunk(2, dim=-1)
        r = torch.sigmoid(wr + ur)
        z = torch.sigmoid(wz + uz - self.gate_bias)
        h = torch.tanh(wg + self.from_rx(r * x))
        return (1 - z) * x + z * h


class RelativeAttention(nn.Module):
    """Single-head attention with the relative positions of Transformer-XL (Dai et al., 2019).

    For a query at step t and a key at step j <= t, with R_d the sinusoidal encoding of the
    distance d = t - j and learned biases u, v:

        q_t = W_q x_t, \\quad k_j = W_k m_j, \\quad v_j = W_v m_j
        s_{tj} = (q_t + u)^\\top k_j + (q_t + v)^\\top W_R R_{t-j}
        \\alpha_{tj} = \\mathrm{softmax}_j(s_{tj} / \\sqrt{H}) \\text{ over the allowed } j,
        \\qquad \\mathrm{out}_t = W_o \\sum_j \\alpha_{tj} v_j

    ``max_distance`` is the largest t - j it will be asked about. u and v start at zero.
    """

    def __init__(self, size: int, max_distance: int):
        super().__init__()
        self.size = size
        self.query = nn.Linear(size, size, bias=False)  # W_q
        self.key_value = nn.Linear(size, 2 * size, bias=False)  # W_k, W_v
        self.position = nn.Linear(size, size, bias=False)  # W_R
        self.out = nn.Linear(size, size, bias=False)  # W_o
        self.u = nn.Parameter(torch.zeros(size))
        self.v = nn.Parameter(torch.zeros(size))
        distances = torch.arange(max_distance + 1)
        # sinusoids need an even width: compute one more column for odd sizes and drop it
        encoding = positional_encoding(distances, size + size % 2)[:, :size].float()  # (D, H)
        self.register_buffer("encoding", encoding, persistent=False)

    def forward(self, queries: Tensor, keys: Tensor, allowed: Tensor, distance: Tensor) -> Tensor:
        """queries (B, T, H), keys (B, M, H), allowed (B, T, M) bool (at least one True per
        query), distance (T, M) int64 in [0, max_distance]. Returns (B, T, H)."""
        B, T, H = queries.shape
        q = self.query(queries)  # (B, T, H)
        k, v = self.key_value(keys).chunk(2, dim=-1)  # (B, M, H) each
        r = self.position(self.encoding.to(queries.dtype))  # (D, H): W_R R_d for every distance d
        content = (q + self.u) @ k.transpose(1, 2)  # (B, T, M)
        by_distance = (q + self.v) @ r.T  # (B, T, D)
        position = by_distance.gather(2, distance.expand(B, T, -1))  # (B, T, M)
        scores = ((content + position) / math.sqrt(H)).masked_fill(~allowed, float("-inf"))
        return self.out(torch.softmax(scores, dim=-1) @ v)  # (B, T, H)


class GTrXL(nn.Module):
    """An MLP followed by one single-head, GRU-gated transformer-XL layer (Parisotto et al.,
    2019, "Stabilizing Transformers for Reinforcement Learning").

    The layer input is E = MLP(o) (B, T, H); M is the stored E of the previous L steps. With
    identity-map reordering (LayerNorm before each sublayer, a ReLU after it) and GRU gates g
    (:class:`GRUGate`) in place of both residual connections:

        \\bar Y = \\mathrm{RelAttention}(\\mathrm{LN}(E), \\mathrm{LN}([\\mathrm{sg}(M), E]))
        Y = g_1(E, \\mathrm{ReLU}(\\bar Y))
        \\bar E = W_2 \\, \\mathrm{ReLU}(W_1 \\mathrm{LN}(Y) + c_1) + c_2
        y = g_2(Y, \\mathrm{ReLU}(\\bar E))

    sg is the stop-gradient on the memory, as in Transformer-XL; the attention is
    :class:`RelativeAttention`, Transformer-XL's relative positions with learned u, v.

    Which steps a step sees: every step t attends to itself and to the previous
    ``memory_length`` steps t - L .. t - 1 of its own episode, and to nothing else. This
    sliding window is the one departure from Transformer-XL, whose queries see the whole
    memory plus the part of the current segment before them, so that what a step sees
    depends on where a segment boundary falls. Here it does not: acting one step at a time
    (the memory is exactly the last L steps) and training on a segment give the same
    outputs. Attention never crosses an episode start and never looks ahead.

    Args:
        input_size: |o|.
        hidden_size: |z|, the size of the attention head, of the position-wise MLP (both its
            layers) and of the preprocessing MLP.
        memory_length: L, how many past steps a step can attend to (default 50, RLlib's
            default memory for its GTrXL, which the paper ran).
        gate_bias: the initial b_g of both GRU gates (2, as in Parisotto et al. and RLlib).
    """

    def __init__(self, input_size: int, hidden_size: int, memory_length: int = 50, gate_bias: float = 2.0):
        super().__init__()
        if memory_length < 1:
            raise ValueError(f"GTrXL needs memory_length >= 1; got {memory_length}")
        self.input_size, self.hidden_size, self.memory_length = input_size, hidden_size, memory_length
        H = hidden_size
        self.mlp = mlp(input_size, H)
        self.norm_attention = nn.LayerNorm(H)
        self.attention = RelativeAttention(H, memory_length)
        self.gate_attention = GRUGate(H, gate_bias)
        self.norm_mlp = nn.LayerNorm(H)
        self.position_wise = nn.Sequential(nn.Linear(H, H), nn.ReLU(), nn.Linear(H, H))
        self.gate_mlp = GRUGate(H, gate_bias)

    def initial_state(self, batch_size: int, device=None, dtype=None) -> GTrXLState:
        device, dtype = placement(self, device, dtype)
        L = self.memory_length
        return GTrXLState(torch.zeros(batch_size, L, self.hidden_size, device=device, dtype=dtype),
                          torch.zeros(batch_size, L, dtype=torch.bool, device=device))

    def forward(self, x: Tensor, state: GTrXLState | None = None, start: Tensor | None = None) -> tuple[Tensor, GTrXLState]:
        state, start = check_input(self, x, state, start)
        L, T = self.memory_length, x.shape[1]
        e = self.mlp(x)  # (B, T, H): the layer inputs E
        inputs = torch.cat([state.memory.detach(), e], dim=1)  # (B, L + T, H): sg(M), then E

        # Episode labels per column: -1 empty slot, 0 the stored episode, k the k-th begun here.
        episode = torch.cat([torch.where(state.valid, 0, -1), torch.cumsum(start.long(), dim=1)], dim=1)  # (B, L + T)
        same = (episode[:, L:, None] == episode[:, None, :]) & (episode >= 0)[:, None, :]  # (B, T, L + T)
        distance = (L + torch.arange(T, device=x.device))[:, None] - torch.arange(L + T, device=x.device)  # (T, L + T)
        allowed = same & ((distance >= 0) & (distance <= L))[None]  # (B, T, L + T): window of L back

        normed = self.norm_attention(inputs)  # (B, L + T, H)
        attended = self.attention(normed[:, L:], normed, allowed, distance.clamp(0, L))  # (B, T, H)
        y = self.gate_attention(e, torch.relu(attended))
        y = self.gate_mlp(y, torch.relu(self.position_wise(self.norm_mlp(y))))  # (B, T, H)

        valid = (episode == episode[:, -1:]) & (episode >= 0)  # (B, L + T): the last episode's columns
        return y, GTrXLState(inputs[:, -L:], valid[:, -L:])


# -- DNC ---------------------------------------------------------------------------------------

def content_weighting(memory: Tensor, keys: Tensor, strength: Tensor, eps: float = 1e-6) -> Tensor:
    """Content-based addressing C(M, k, \\beta)[i] = softmax_i(\\beta \\cos(k, M[i])).

    memory (B, N, W), keys (B, K, W), strength (B, K) -> (B, K, N). The norms carry an
    epsilon, so an all-zero memory (the empty one) gives uniform weights, not NaNs.
    """
    dot = keys @ memory.transpose(1, 2)  # (B, K, N)
    key_norm = (keys.square().sum(-1) + eps).sqrt()  # (B, K)
    cell_norm = (memory.square().sum(-1) + eps).sqrt()  # (B, N)
    cosine = dot / (key_norm[:, :, None] * cell_norm[:, None, :])  # (B, K, N)
    return torch.softmax(strength[:, :, None] * cosine, dim=-1)


def allocation_weighting(usage: Tensor, eps: float = 1e-6) -> Tensor:
    """Dynamic allocation: with \\phi the cell indices sorted by ascending usage (the free list),

        a[\\phi_j] = (1 - u[\\phi_j]) \\prod_{i < j} u[\\phi_i]

    usage (B, N) -> (B, N). The sort contributes indices only; the gradient flows through the
    gathered usages. Usages are lifted to at least eps so that the product has no exact zeros.
    """
    usage = eps + (1 - eps) * usage
    order = torch.argsort(usage, dim=1, stable=True)  # (B, N): least used first
    ordered = usage.gather(1, order)  # (B, N)
    before = torch.cumprod(torch.cat([torch.ones_like(ordered[:, :1]), ordered[:, :-1]], dim=1), dim=1)  # (B, N)
    return ((1 - ordered) * before).gather(1, torch.argsort(order, dim=1))  # (B, N): back in cell order


class DNC(nn.Module):
    """An MLP followed by a differentiable neural computer (Graves et al., 2016) with an LSTM
    controller; N memory cells of width W, R read heads, all of it sized by |z|.

    Per step, with e_t = MLP(o_t) and the previous read vectors r_{t-1}:

        h_t = \\mathrm{LSTM}([e_t; r^1_{t-1}; ..; r^R_{t-1}], h_{t-1})
        \\xi_t = W_\\xi h_t \\to k^{r,i}, \\beta^{r,i}, k^w, \\beta^w, e, v, f^i, g^a, g^w, \\pi^i
        (strengths 1 + softplus, e, f, g^a, g^w sigmoids, read modes \\pi^i a softmax over 3)

    Write (usage, allocation, content, then erase and add):

        \\psi_t = \\prod_i (1 - f^i w^{r,i}_{t-1}), \\quad
        u_t = (u_{t-1} + w^w_{t-1} - u_{t-1} \\odot w^w_{t-1}) \\odot \\psi_t
        a_t = \\mathrm{alloc}(u_t), \\quad c^w_t = C(M_{t-1}, k^w, \\beta^w)
        w^w_t = g^w (g^a a_t + (1 - g^a) c^w_t)
        M_t = M_{t-1} \\odot (1 - w^w_t e^\\top) + w^w_t v^\\top

    Temporal links (no self-links) and precedence:

        L_t[i, j] = (1 - w^w_t[i] - w^w_t[j]) L_{t-1}[i, j] + w^w_t[i] p_{t-1}[j], \\quad L_t[i, i] = 0
        p_t = (1 - \\textstyle\\sum_i w^w_t[i]) p_{t-1} + w^w_t

    Read (backward, content and forward modes):

        f^i_t = L_t w^{r,i}_{t-1}, \\quad b^i_t = L_t^\\top w^{r,i}_{t-1},
        c^{r,i}_t = C(M_t, k^{r,i}, \\beta^{r,i})
        w^{r,i}_t = \\pi^i[1] b^i_t + \\pi^i[2] c^{r,i}_t + \\pi^i[3] f^i_t, \\quad r^i_t = M_t^\\top w^{r,i}_t

    Output: y_t = W_y [h_t; r^1_t; ..; r^R_t] + b_y.

    |z| = ``hidden_size`` is the controller LSTM size, the word width W and the number of
    memory cells N, as in the paper's table; the preprocessing MLP is |z| wide too. The
    empty memory is all zeros (memory, usage, links, weights, reads, controller). The DNC
    loops over time, one step per observation; that is inherent to it.

    Args:
        input_size: |o|.
        hidden_size: |z|.
        num_reads: R, the number of read heads. The paper does not give it; RLlib's DNC model
            (which the paper ran) defaults to 4. The default here, 1, keeps the model small;
            pass ``num_reads=4`` for RLlib's setting.
        eps: the epsilon of the cosine similarity and of the allocation's product.
    """

    def __init__(self, input_size: int, hidden_size: int, num_reads: int = 1, eps: float = 1e-6):
        super().__init__()
        if num_reads < 1:
            raise ValueError(f"DNC needs num_reads >= 1; got {num_reads}")
        self.input_size, self.hidden_size, self.num_reads, self.eps = input_size, hidden_size, num_reads, eps
        H = N = W = hidden_size
        R = num_reads
        self.num_cells, self.word_size = N, W
        self.mlp = mlp(input_size, H)
        self.controller = nn.LSTMCell(H + R * W, H)
        # read keys, read strengths, write key, write strength, erase, write vector,
        # free gates, allocation gate, write gate, read modes
        self.interface_sizes = [R * W, R, W, 1, W, W, R, 1, 1, 3 * R]
        self.interface = nn.Linear(H, sum(self.interface_sizes))
        self.output = nn.Linear(H + R * W, H)

    def initial_state(self, batch_size: int, device=None, dtype=None) -> DNCState:
        device, dtype = placement(self, device, dtype)
        B, N, W, R, H = batch_size, self.num_cells, self.word_size, self.num_reads, self.hidden_size

        def zeros(*shape):
            return torch.zeros(B, *shape, device=device, dtype=dtype)

        return DNCState(zeros(N, W), zeros(N), zeros(N, N), zeros(N), zeros(R, N), zeros(N), zeros(R, W),
                        zeros(H), zeros(H))

    def forward(self, x: Tensor, state: DNCState | None = None, start: Tensor | None = None) -> tuple[Tensor, DNCState]:
        state, start = check_input(self, x, state, start)
        e = self.mlp(x)  # (B, T, H)
        any_start = start.any(dim=0).tolist()
        no_self_link = 1 - torch.eye(self.num_cells, device=x.device, dtype=x.dtype)  # (N, N)
        outputs = []
        for t in range(x.shape[1]):
            if any_start[t]:
                state = state.reset(start[:, t])
            y, state = self.step(e[:, t], state, no_self_link)
            outputs.append(y)
        return torch.stack(outputs, dim=1), state  # (B, T, H)

    def step(self, e: Tensor, s: DNCState, no_self_link: Tensor) -> tuple[Tensor, DNCState]:
        """One step of the DNC: e (B, H) the preprocessed observation -> y (B, H), next state."""
        B, R, W = e.shape[0], self.num_reads, self.word_size
        h, c = self.controller(torch.cat([e, s.read_vectors.flatten(1)], dim=1), (s.h, s.c))  # (B, H)
        (read_keys, read_strength, write_key, write_strength, erase, write_vector, free, allocation_gate,
         write_gate, modes) = torch.split(self.interface(h), self.interface_sizes, dim=1)
        read_keys = read_keys.view(B, R, W)  # (B, R, W)
        read_strength = 1 + nn.functional.softplus(read_strength)  # (B, R)
        write_strength = 1 + nn.functional.softplus(write_strength)  # (B, 1)
        erase, free = torch.sigmoid(erase), torch.sigmoid(free)
        allocation_gate, write_gate = torch.sigmoid(allocation_gate), torch.sigmoid(write_gate)  # (B, 1)
        modes = torch.softmax(modes.view(B, R, 3), dim=-1)  # (B, R, 3): backward, content, forward

        # write: usage with free gates and retention, allocation, content, erase and add
        retention = torch.prod(1 - free[:, :, None] * s.read_weights, dim=1)  # (B, N)
        usage = (s.usage + s.write_weights - s.usage * s.write_weights) * retention  # (B, N)
        allocation = allocation_weighting(usage, self.eps)  # (B, N)
        content = content_weighting(s.memory, write_key[:, None], write_strength, self.eps)[:, 0]  # (B, N)
        write = write_gate * (allocation_gate * allocation + (1 - allocation_gate) * content)  # (B, N)
        memory = s.memory * (1 - write[:, :, None] * erase[:, None, :])  # (B, N, W): erase
        memory = memory + write[:, :, None] * write_vector[:, None, :]  # (B, N, W): add

        # temporal links and precedence
        link = (1 - write[:, :, None] - write[:, None, :]) * s.link + write[:, :, None] * s.precedence[:, None, :]
        link = link * no_self_link  # (B, N, N)
        precedence = (1 - write.sum(dim=1, keepdim=True)) * s.precedence + write  # (B, N)

        # read: backward, content and forward modes
        forward = s.read_weights @ link.transpose(1, 2)  # (B, R, N): L w
        backward = s.read_weights @ link  # (B, R, N): L^T w
        content = content_weighting(memory, read_keys, read_strength, self.eps)  # (B, R, N)
        read_weights = modes[..., 0:1] * backward + modes[..., 1:2] * content + modes[..., 2:3] * forward  # (B, R, N)
        read_vectors = read_weights @ memory  # (B, R, W)

        y = self.output(torch.cat([h, read_vectors.flatten(1)], dim=1))  # (B, H)
        return y, DNCState(memory, usage, link, precedence, read_weights, write, read_vectors, h, c)
