"""The learned topological prior: Gumbel top-K over the past, Eqs. (11)-(14) of the paper.

For the new vertex o_t and every earlier vertex o_i of its episode,

    l_i   = \\phi_\\theta(e_p(o_i) \\,\\|\\, e_p(o_t))                      (11)
    g_i^k = -\\log(-\\log u), \\quad u \\sim U(0, 1), \\quad k = 1..K       (12)
    N(o_t) = \\{ \\arg\\max_i (l_i + g_i^k) \\mid k = 1..K \\}               (13, 14)

so the neighbourhood holds between 1 and K distinct vertices (K draws with replacement from
the same categorical, softmax(l)). The paper writes log l_i inside the softmax; with an
unconstrained network output that logarithm is undefined for negative values, so here phi's
output *is* the log-probability (the logit), which is what the sampling needs anyway.

Forward pass: hard 0/1 edges. Backward pass: straight-through, through the relaxed union
1 - prod_k (1 - softmax((l + g^k) / tau)_i), the probability that vertex i is drawn at least
once by K relaxed samples; every candidate edge receives a gradient, so phi trains end to end.

The noise is a hash of (episode seed, t, i, k) rather than a draw from a running generator:
stepping an episode one vertex at a time, replaying it in parallel, or replaying a segment
from a saved state all see the same u, hence the same edges. Being a pure function of the
rows, it is also kept for segments that are replayed again (PPO replays each segment once
per epoch): see :meth:`LearnedPrior.noise`.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import torch
from torch import Tensor, nn

from .graph import Edges, Vertices, hash32
from .priors import Prior

__all__ = ["LearnedPrior", "positional_encoding", "gumbel_noise", "straight_through_topk"]


def positional_encoding(time: Tensor, size: int) -> Tensor:
    """The sinusoidal encoding of Vaswani et al. (2017): (...) int steps -> (..., size)."""
    if size < 2 or size % 2:
        raise ValueError(f"positional encoding size must be a positive even number; got {size}")
    freq = torch.exp(torch.arange(0, size, 2, device=time.device) * (-math.log(10000.0) / size))  # (size/2,)
    angle = time.clamp(min=0)[..., None].double() * freq.double()  # (..., size/2)
    return torch.stack([angle.sin(), angle.cos()], dim=-1).flatten(-2)  # (..., size)


def gumbel_noise(seed: Tensor, q_time: Tensor, k_time: Tensor, k: int, dtype=torch.float32) -> Tensor:
    """Reproducible Gumbel(0, 1) noise g[b, t, i, k] = -log(-log u) (Eq. 12).

    seed (B, T), q_time (B, T), k_time (B, M) int64 -> (B, T, M, K). u is a hash of
    (seed, t, i, k) mapped to the open interval (0, 1), so -log(-log u) is always finite.
    """
    return _noise_of(seed, query_hash(q_time), key_hash(k_time, k), dtype)


def query_hash(q_time: Tensor) -> Tensor:
    """The part of gumbel_noise's hash that a new vertex's time gives: (...) -> (...)."""
    return hash32(q_time * 0x10001 + 7)


def key_hash(k_time: Tensor, k: int) -> Tensor:
    """The part of gumbel_noise's hash that an earlier vertex's time gives, for each of the K
    draws: (...) -> (..., K)."""
    return hash32(k_time[..., None] * 0x3FF + torch.arange(k, device=k_time.device) + 0x2545F491)


def _noise_of(seed: Tensor, q_hash: Tensor, k_hash: Tensor, dtype) -> Tensor:
    """gumbel_noise from the seeds (B, T) and the hashes of the times, q_hash (B, T) and
    k_hash (B, M, K)."""
    h = hash32(seed[:, :, None, None] + q_hash[:, :, None, None])  # (B, T, 1, 1)
    h = hash32(h + k_hash.transpose(1, 2).contiguous()[:, None])  # (B, T, K, M)
    u = ((h >> 8).double() + 0.5) / float(1 << 24)  # 24 bits, exactly in (0, 1)
    # made (B, T, K, M), the layout straight_through_topk reads, and returned as (B, T, M, K)
    return (-torch.log(-torch.log(u))).to(dtype).transpose(2, 3)


def straight_through_topk(logits: Tensor, noise: Tensor, temperature: float = 1.0) -> Tensor:
    """Hard-forward, soft-backward union of K Gumbel-argmax samples (Eqs. 13-14).

    logits (B, T, M) with -inf where an edge is not allowed; noise (B, T, M, K).
    Returns weights (B, T, M): exactly 0/1 in value, with the gradient of the relaxed union.
    Rows with no allowed edge get all-zero weights.
    """
    # the draws laid out (B, T, K, M), so that each draw's argmax and softmax run along
    # contiguous memory (gumbel_noise and LearnedPrior.noise already store them so)
    noise = noise.transpose(2, 3).contiguous()
    allowed = torch.isfinite(logits).any(dim=-1, keepdim=True)  # (B, T, 1)
    if not (torch.is_grad_enabled() and logits.requires_grad):  # no gradient to shape: the value alone
        # 1 at every vertex some draw's argmax picked (in a row with no allowed edge every
        # draw is -inf and picks column 0, which the mask clears)
        picked = (logits[:, :, None] + noise).argmax(dim=-1)  # (B, T, K)
        return torch.zeros_like(logits).scatter_(2, picked, 1.0) * allowed
    # a row with no allowed edge draws over zeros rather than -inf (no softmax of all -inf);
    # its weights are then cleared, and so is its gradient
    safe = torch.where(allowed, logits, torch.zeros_like(logits))
    return _RelaxedUnion.apply(safe, noise, float(temperature)) * allowed


class _RelaxedUnion(torch.autograd.Function):
    """The straight-through union in one autograd node. Forward: 1 at every vertex some
    draw's argmax picked. Backward: the gradient of the relaxed union
    U = 1 - prod_k (1 - s_k), s_k = softmax((l + g_k) / tau), written out:

        dU/ds_k = prod_{j != k} (1 - s_j)     (prefix and suffix products over the K draws)
        dl      = sum_k s_k * (G_k - <s_k, G_k>) / tau,   G_k = grad * dU/ds_k

    which is what autograd would make of the same formula from about twice as many passes
    over the (B, T, K, M) draws (tests/test_learned.py compares the two)."""

    @staticmethod
    def forward(ctx, logits: Tensor, noise: Tensor, temperature: float) -> Tensor:
        # logits (B, T, M), noise (B, T, K, M) -> (B, T, M)
        perturbed = logits[:, :, None] + noise  # (B, T, K, M)
        hard = torch.zeros_like(logits).scatter_(2, perturbed.argmax(dim=-1), 1.0)
        if temperature != 1.0:
            perturbed.div_(temperature)
        ctx.save_for_backward(torch.softmax(perturbed, dim=-1))
        ctx.temperature = temperature
        return hard

    @staticmethod
    def backward(ctx, grad: Tensor):
        soft, = ctx.saved_tensors  # (B, T, K, M)
        K = soft.shape[2]
        missed = 1 - soft
        g = torch.empty_like(soft)  # G_k = grad * prod_{j < k} missed_j * prod_{j > k} missed_j
        before = grad
        for k in range(K):
            g[:, :, k] = before
            if k + 1 < K:
                before = before * missed[:, :, k]
        after = None
        for k in range(K - 1, 0, -1):
            after = missed[:, :, k] if after is None else after * missed[:, :, k]
            g[:, :, k - 1] *= after
        g.mul_(soft)  # s_k * G_k
        # sum_k (s_k G_k - s_k <s_k, G_k>)
        dl = g.sum(dim=2) - torch.einsum("btkm,btk->btm", soft, g.sum(dim=-1))
        if ctx.temperature != 1.0:
            dl = dl / ctx.temperature
        return dl, None, None


class LearnedPrior(Prior):
    """GCML's prior: phi, a two-layer MLP with LayerNorm and ReLU over positional encodings,
    scores every earlier vertex of the episode; K Gumbel draws pick 1..K neighbours.

    Args:
        hidden_size: width of phi's hidden layer (the paper uses ``|z|``).
        k: K, the number of draws (the paper uses 5); must be >= 1. K may exceed the number
            of earlier vertices: draws are with replacement, so a vertex with p earlier
            vertices gets at most min(K, p) distinct neighbours (and the first vertex none).
        encoding_size: size of e_p.
        temperature: tau of the relaxed samples used for the backward pass.
        obs_size: if given, phi also sees the two observations beside their encodings,
            l_i = phi(e_p(i) || o_i || e_p(t) || o_t), so edges can depend on content.
    """

    noisy = True  # the Gumbel draws

    def __init__(self, hidden_size: int = 32, k: int = 5, encoding_size: int = 16,
                 temperature: float = 1.0, obs_size: int | None = None):
        super().__init__()
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"LearnedPrior needs K >= 1 draws; got k={k!r}")
        if not temperature > 0:
            raise ValueError(f"LearnedPrior temperature must be > 0; got {temperature!r}")
        self.k, self.encoding_size, self.temperature = k, encoding_size, float(temperature)
        self.obs_size = obs_size
        width = encoding_size + (obs_size or 0)
        # phi(x_i || x_t): its first layer is linear in the concatenation, so it is computed as
        # A x_i + B x_t, per vertex rather than per pair (same function, T*M times less work).
        self.first_key = nn.Linear(width, hidden_size)
        self.first_query = nn.Linear(width, hidden_size, bias=False)
        self.rest = nn.Sequential(nn.LayerNorm(hidden_size), nn.ReLU(), nn.Linear(hidden_size, 1))
        self._tables: dict = {}  # see encodings()
        self._noise_rows: OrderedDict = OrderedDict()  # see noise()
        self._noise_numbers = 0  # how many numbers _noise_rows holds

    #: How many numbers of replayed noise :meth:`noise` keeps at most (2^22: 16 MiB in float32);
    #: the least recently used rows go first.
    noise_numbers = 1 << 22

    def features(self, v: Vertices) -> Tensor:
        x = self.encodings(v.time, v.obs.dtype)  # (B, M, E)
        return torch.cat([x, v.obs], dim=-1) if self.obs_size else x

    def encodings(self, time: Tensor, dtype=torch.float32) -> Tensor:
        """``positional_encoding(time, encoding_size)`` in ``dtype``, read from a table of the
        steps seen so far (grown by doubling), so the sines and cosines of a step are computed
        once, not at every call that sees it: the same numbers."""
        need = int(time.max()) + 1 if time.numel() else 1
        table = self._tables.get((dtype, time.device))
        if table is None or table.shape[0] < need:
            size = max(need, 2 * (table.shape[0] if table is not None else 64))
            table = positional_encoding(torch.arange(size, device=time.device), self.encoding_size).to(dtype)
            self._tables[dtype, time.device] = table
        return table[time.clamp(min=0)]

    def time_hashes(self, q_time: Tensor, k_time: Tensor) -> tuple[Tensor, Tensor]:
        """``query_hash(q_time)`` and ``key_hash(k_time, k)``, read from tables of the steps seen
        so far (from -1, an empty slot's time; grown by doubling), so that an acting step
        hashes a step's time once, not at every later step: the same numbers."""
        need = int(k_time.max()) + 2 if k_time.numel() else 2
        tables = self._tables.get(("hash", self.k, k_time.device))
        if tables is None or tables[0].shape[0] < need:
            size = max(need, 2 * (tables[0].shape[0] if tables is not None else 64))
            steps = torch.arange(-1, size - 1, device=k_time.device)
            tables = (query_hash(steps), key_hash(steps, self.k))
            self._tables["hash", self.k, k_time.device] = tables
        return tables[0][q_time + 1], tables[1][k_time + 1]

    #: Below this share of candidate pairs, phi is evaluated on the candidate pairs alone
    #: rather than on every (new, earlier) pair and then masked. In PPO's replays on CartPole
    #: about a fifth of the pairs are candidates (episodes begin inside segments, stored
    #: episodes are short; ``python -m gcmlite.bench --learned`` counts them), and picking them
    #: out costs about as much again per pair as phi's broadcast: the two ways cost the same
    #: near two thirds. Both give the same logits.
    gather_below = 0.5

    def logits(self, v: Vertices) -> Tensor:
        """l[b, t, i] of Eq. (11) for allowed edges, -inf elsewhere: (B, T, M)."""
        x = self.features(v)
        query, key = self.first_query(x[:, -v.num_new:]), self.first_key(x)  # (B, T, H), (B, M, H)
        allowed = v.candidates()
        norm, _, out = self.rest  # phi after its first layer: LayerNorm, ReLU, Linear
        # (the ReLUs run in place on LayerNorm's output, which LayerNorm's backward does not read)
        count = int(allowed.sum())
        if count >= self.gather_below * allowed.numel():  # every pair, then masked
            pair = query[:, :, None] + key[:, None]  # (B, T, M, H)
            logit = out(norm(pair).relu_()).squeeze(-1)  # (B, T, M)
            return logit.masked_fill(~allowed, float("-inf"))
        # the candidate pairs alone, in the row-major order masked_scatter fills them back
        B, T, M = allowed.shape
        b, t, i = allowed.nonzero(as_tuple=True)  # (P,) each
        pair = query.reshape(B * T, -1).index_select(0, b * T + t) + key.reshape(B * M, -1).index_select(0, b * M + i)
        values = out(norm(pair).relu_()).squeeze(-1)  # (P,)
        return torch.full_like(allowed, float("-inf"), dtype=values.dtype).masked_scatter(allowed, values)

    def noise(self, v: Vertices, dtype=torch.float32) -> Tensor:
        """The Gumbel noise g of Eq. (12) for the new vertices of ``v``: (B, T, M, K).

        Each row's noise is a function of the row's episode seeds and times alone, and a
        segment (T > 1) is usually replayed many times (PPO passes over each one once per
        epoch, in a new order of rows), so the rows of segments are kept, up to
        ``noise_numbers`` numbers in all, and a row seen before gets its noise back instead of
        hashing it again: the same numbers, made once. Single steps (T = 1) are not kept; they
        are not replayed."""
        T = v.num_new
        seed, q_time, k_time = v.new_seed, v.time[:, -T:], v.time
        if T == 1:  # an acting step: the times' hashes from a table, the same numbers
            q_hash, k_hash = self.time_hashes(q_time, k_time)
            return _noise_of(seed, q_hash, k_hash, dtype)
        rows = torch.cat([seed, q_time, k_time], dim=1).cpu().numpy()  # (B, 2T + M): all the noise depends on
        keys = [(T, self.k, str(dtype), row.tobytes()) for row in rows]
        kept = self._noise_rows
        new = [b for b, key in enumerate(keys) if key not in kept]
        if new:
            b = torch.tensor(new, device=seed.device)
            for key, row in zip((keys[i] for i in new), gumbel_noise(seed[b], q_time[b], k_time[b], self.k, dtype)):
                if key not in kept:
                    self._noise_numbers += row.numel()
                kept[key] = row.clone()  # its own storage, not a view of the batch's
        for key in keys:
            kept.move_to_end(key)
        # each kept row is (T, M, K) over (T, K, M) storage, as gumbel_noise makes it
        out = torch.stack([kept[key].transpose(1, 2) for key in keys]).transpose(2, 3)
        while self._noise_numbers > self.noise_numbers:
            self._noise_numbers -= kept.popitem(last=False)[1].numel()
        return out

    def dense(self, v: Vertices) -> Tensor:
        logits = self.logits(v)
        return straight_through_topk(logits, self.noise(v, logits.dtype), self.temperature)

    def sparse(self, v: Vertices) -> Edges:
        # Every allowed edge is listed, the unselected ones with weight 0 in value: the
        # straight-through gradient reaches all of them, as it does in the dense form.
        b, q, k = v.candidates().nonzero(as_tuple=True)
        return Edges(b, q, k, self.dense(v)[b, q, k])

    def extra_repr(self) -> str:
        return f"k={self.k}, encoding_size={self.encoding_size}, temperature={self.temperature}"
