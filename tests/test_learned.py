"""The learned prior: Gumbel-max sampling, straight-through gradients, reproducible noise."""
import pytest
import torch

import gcmlite as g
import gcmlite.core.learned
from gcmlite.core.graph import build_vertices
from gcmlite.core.learned import gumbel_noise, positional_encoding, straight_through_topk

PAPER_LOGITS = torch.tensor([5.0, 4.0, 6.0, 1.0])  # the paper's Figure 3, o_1..o_4 at t = 5


def test_gumbel_argmax_samples_the_softmax():
    n = 40_000
    seeds = torch.arange(n)[:, None]  # one "episode" per sample
    noise = gumbel_noise(seeds, torch.full((n, 1), 4), torch.arange(4).expand(n, 4), k=1)  # (n, 1, 4, 1)
    picks = (PAPER_LOGITS + noise[:, 0, :, 0]).argmax(dim=1)
    freq = torch.bincount(picks, minlength=4).float() / n
    torch.testing.assert_close(freq, torch.softmax(PAPER_LOGITS, 0), atol=0.01, rtol=0)


def test_noise_is_reproducible_and_finite():
    seed = torch.tensor([[7, 7]])
    t = torch.tensor([[3, 4]])
    keys = torch.arange(5)[None]
    a = gumbel_noise(seed, t, keys, 3)
    assert torch.equal(a, gumbel_noise(seed, t, keys, 3))
    assert not torch.equal(a, gumbel_noise(seed + 1, t, keys, 3))
    assert torch.isfinite(a).all()
    assert not torch.equal(a[..., 0], a[..., 1])  # the K draws differ
    assert not torch.equal(a[0, 0], a[0, 1])  # and so do different steps t


def test_straight_through_is_hard_forward_soft_backward():
    torch.manual_seed(0)
    logits = torch.randn(2, 3, 6, dtype=torch.float64, requires_grad=True)
    mask = torch.ones(2, 3, 6, dtype=torch.bool)
    mask[0, 0] = False  # a vertex with no past
    mask[1, :, 4:] = False
    masked = logits.masked_fill(~mask, float("-inf"))
    noise = gumbel_noise(torch.zeros(2, 3, dtype=torch.long), torch.arange(3).expand(2, 3), torch.arange(6).expand(2, 6), 4, torch.float64)
    w = straight_through_topk(masked, noise, temperature=0.7)
    assert set(w.detach().unique().tolist()) <= {0.0, 1.0}
    assert w[0, 0].sum() == 0 and (w[1, :, 4:] == 0).all()
    sizes = w.detach().sum(-1)[mask.any(-1)]
    assert ((sizes >= 1) & (sizes <= 4)).all()

    def relaxed(logits):
        x = logits.masked_fill(~mask, float("-inf"))[..., None] + noise
        x = torch.where(mask.any(-1, keepdim=True)[..., None], x, torch.zeros_like(x))
        soft = torch.softmax(x / 0.7, dim=2)
        return (1 - torch.prod(1 - soft, dim=-1)) * mask.any(-1, keepdim=True)

    r = torch.randn(2, 3, 6, dtype=torch.float64)
    st_grad = torch.autograd.grad((w * r).sum(), logits)[0]
    soft_grad = torch.autograd.grad((relaxed(logits) * r).sum(), logits)[0]
    torch.testing.assert_close(st_grad, soft_grad)
    assert torch.autograd.gradcheck(relaxed, (logits,))
    assert torch.isfinite(st_grad).all()


@pytest.mark.parametrize("k", [1, 2, 5])
@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_the_written_out_backward_is_autograds_of_the_relaxed_union(k, temperature):
    """straight_through_topk's backward is written out (one autograd node); it must be the
    gradient autograd takes of 1 - prod_k(1 - softmax((l + g_k) / tau)), also in rows with a
    single allowed edge (a softmax of exactly 1), rows with none, and ties of the draws."""
    torch.manual_seed(1)
    B, T, M = 3, 5, 7
    logits = torch.randn(B, T, M, dtype=torch.float64, requires_grad=True)
    mask = torch.rand(B, T, M) < 0.6
    mask[0, 0] = False  # no edge
    mask[0, 1] = False
    mask[0, 1, 3] = True  # exactly one edge: its softmax is 1, 1 - s is 0
    mask[1, 2] = True  # every edge
    noise = gumbel_noise(torch.arange(B)[:, None].expand(B, T), torch.arange(T).expand(B, T),
                         torch.arange(M).expand(B, M), k, torch.float64)
    noise[2, 0, :, 0] = 0.0  # draws with ties inside a row

    def relaxed(logits):
        x = logits.masked_fill(~mask, float("-inf"))[..., None] + noise  # (B, T, M, K)
        x = torch.where(mask.any(-1, keepdim=True)[..., None], x, torch.zeros_like(x))
        soft = torch.softmax(x / temperature, dim=2)
        return (1 - torch.prod(1 - soft, dim=-1)) * mask.any(-1, keepdim=True)

    w = straight_through_topk(logits.masked_fill(~mask, float("-inf")), noise, temperature)
    for r in (torch.randn(B, T, M, dtype=torch.float64), torch.ones(B, T, M, dtype=torch.float64)):
        ours = torch.autograd.grad((w * r).sum(), logits, retain_graph=True)[0]
        theirs = torch.autograd.grad((relaxed(logits) * r).sum(), logits)[0]
        torch.testing.assert_close(ours, theirs, rtol=1e-12, atol=1e-12)
    assert (ours[0, :2] == 0).all() and torch.isfinite(ours).all()


def test_the_hash_tables_of_an_acting_step_give_gumbel_noise_exactly():
    """An acting step reads the hashes of its times from tables (grown as episodes get
    longer); its noise is gumbel_noise's, bit for bit, empty slots (time -1) included."""
    from gcmlite.core.learned import _noise_of

    prior = g.LearnedPrior(8, k=4)
    gen = torch.Generator().manual_seed(0)
    for longest in (10, 70, 300, 1000):  # the tables grow past 64, 128, ...
        seed = torch.randint(0, 2**31 - 1, (5, 1), generator=gen)
        k_time = torch.randint(-1, longest, (5, 40), generator=gen)
        q_time = k_time[:, -1:]
        q_hash, k_hash = prior.time_hashes(q_time, k_time)
        assert torch.equal(_noise_of(seed, q_hash, k_hash, torch.float32),
                           gumbel_noise(seed, q_time, k_time, 4))
    assert prior._tables["hash", 4, torch.device("cpu")][0].shape[0] >= int(k_time.max()) + 2 > 300


def episode(T=12, F=3, B=2):
    x = torch.randn(B, T, F)
    start = torch.zeros(B, T, dtype=torch.bool)
    start[:, 0] = True
    return x, start


def test_neighbourhood_sizes_and_the_first_steps():
    torch.manual_seed(0)
    prior = g.LearnedPrior(16, k=5)
    gcm = g.GCM(3, 4, prior)
    x, start = episode()
    e = gcm.edges(x, gcm.initial_state(2), start)
    for b in range(2):
        for t in range(12):
            n = e.key[(e.batch == b) & (e.query == t)]
            assert 1 <= len(n) <= min(5, t) if t else len(n) == 0
            assert len(set(n.tolist())) == len(n) and (n < t).all()
        assert e.key[(e.batch == b) & (e.query == 1)].tolist() == [0]  # K = 5 > the past: one edge


def test_replay_gives_the_same_edges_and_new_seeds_give_new_ones():
    torch.manual_seed(0)
    gcm = g.GCM(3, 4, g.LearnedPrior(16, k=3))
    x, start = episode(T=30)
    s0 = gcm.initial_state(2)
    e1, e2 = gcm.edges(x, s0, start), gcm.edges(x, s0, start)
    assert torch.equal(e1.key, e2.key) and torch.equal(e1.query, e2.query)
    e3 = gcm.edges(x, gcm.initial_state(2), start)
    assert not (len(e1) == len(e3) and torch.equal(e1.key, e3.key))
    # the same episode in two rows with different seeds gets different edges
    x_same = x[:1].expand(2, -1, -1)
    e = gcm.edges(x_same, s0, start)
    rows = [e.key[e.batch == b].tolist() for b in range(2)]
    assert rows[0] != rows[1]


def test_each_episode_of_a_row_gets_its_own_noise():
    torch.manual_seed(0)
    gcm = g.GCM(3, 4, g.LearnedPrior(16, k=3))
    x1 = torch.randn(1, 20, 3)
    x = torch.cat([x1, x1], dim=1)  # the same episode twice in one row
    start = torch.zeros(1, 40, dtype=torch.bool)
    start[0, 0] = start[0, 20] = True
    v = build_vertices(gcm.initial_state(1), x, start)[0]
    w = gcm.neighbourhoods(v).detach()[0]  # (40, 40) over segment columns
    first, second = w[:20, :20], w[20:, 20:]
    assert first.sum() > 0 and second.sum() > 0 and w[20:, :20].sum() == 0
    assert not torch.equal(first, second)


def test_negative_logits_give_no_nan_and_phi_learns():
    torch.manual_seed(0)
    prior = g.LearnedPrior(8, k=3)
    with torch.no_grad():
        prior.rest[-1].bias.fill_(-50.0)  # every logit very negative: log(l) would be NaN
    gcm = g.GCM(3, 4, prior)
    x, start = episode()
    y, _ = gcm(x, None, start)
    assert torch.isfinite(y).all()
    y.square().sum().backward()
    grads = [p.grad for p in prior.parameters()]
    assert all(torch.isfinite(gr).all() for gr in grads)
    assert prior.first_key.weight.grad.abs().sum() > 0  # the straight-through gradient reaches phi


def test_observation_aware_phi_depends_on_content():
    torch.manual_seed(0)
    prior = g.LearnedPrior(8, k=2, obs_size=3)
    x, start = episode(B=1)
    v1 = build_vertices(g.GCM(3, 4).initial_state(1), x, start)[0]
    v2 = build_vertices(g.GCM(3, 4).initial_state(1), x + 1, start)[0]
    assert not torch.allclose(prior.logits(v1)[torch.isfinite(prior.logits(v1))],
                              prior.logits(v2)[torch.isfinite(prior.logits(v2))])


def test_positional_encoding():
    pe = positional_encoding(torch.arange(4), 6)
    assert pe.shape == (4, 6)
    torch.testing.assert_close(pe[0], torch.tensor([0.0, 1, 0, 1, 0, 1], dtype=pe.dtype))
    with pytest.raises(ValueError, match="positive even number"):
        positional_encoding(torch.arange(3), 5)


def test_bad_options():
    with pytest.raises(ValueError, match="K >= 1"):
        g.LearnedPrior(8, k=0)
    with pytest.raises(ValueError, match="temperature must be > 0"):
        g.LearnedPrior(8, k=2, temperature=0.0)


def segment_vertices(M=40, T=8, B=3, seed=0):
    """Vertices of B rows holding one episode each: M - T stored vertices, then T new ones."""
    time = torch.arange(M).expand(B, M).clone()
    return g.core.graph.Vertices(torch.zeros(B, M, 3), time, torch.zeros(B, M, dtype=torch.long), T,
                            torch.arange(B) + 100 * seed, torch.zeros(B, dtype=torch.long))


def fresh_noise(v, k):
    T = v.num_new
    return gumbel_noise(v.new_seed, v.time[:, -T:], v.time, k)


def test_replayed_segments_get_their_noise_back_unchanged(monkeypatch):
    prior = g.LearnedPrior(8, k=3)
    v = segment_vertices()
    first = prior.noise(v)
    assert torch.equal(first, fresh_noise(v, 3)) and len(prior._noise_rows) == 3
    # each kept row owns its storage: evicting it frees its numbers, not a view of the batch's
    assert all(r.untyped_storage().nbytes() == r.numel() * r.element_size() for r in prior._noise_rows.values())
    # the same rows in another order (a new epoch): the kept rows, in that order
    order = torch.tensor([2, 0, 1])
    w = g.core.graph.Vertices(v.obs[order], v.time[order], v.episode[order], v.num_new, v.row_seed[order], v.row_episode[order])
    assert torch.equal(prior.noise(w), first[order]) and len(prior._noise_rows) == 3
    # the same seeds and new steps, but one earlier column an empty slot: noise of its own
    u = segment_vertices()
    u.time[:, 5], u.episode[:, 5] = -1, -1
    assert torch.equal(prior.noise(u), fresh_noise(u, 3)) and len(prior._noise_rows) == 6
    # single steps are not kept, and no more than noise_numbers numbers are
    one = segment_vertices(M=20, T=1)
    assert torch.equal(prior.noise(one), fresh_noise(one, 3)) and len(prior._noise_rows) == 6
    row = first[0].numel()  # numbers in one row of noise
    prior.noise_numbers = 10 * row
    for s in range(30):
        x = segment_vertices(seed=s + 1)
        assert torch.equal(prior.noise(x), fresh_noise(x, 3))
    assert len(prior._noise_rows) == 10 and prior._noise_numbers == 10 * row
    # two rows of one call alike (the same episode and seed): kept once, counted once
    twins = segment_vertices()
    twins.row_seed[:] = 999
    assert torch.equal(prior.noise(twins), fresh_noise(twins, 3))
    assert prior._noise_numbers == sum(r.numel() for r in prior._noise_rows.values()) == 10 * row
    # the least recently used rows went: the last segment is still kept, and not hashed again
    made = []
    monkeypatch.setattr(gcmlite.core.learned, "gumbel_noise", lambda *a: made.append(a) or gumbel_noise(*a))
    assert torch.equal(prior.noise(x), fresh_noise(x, 3)) and not made
    assert torch.equal(prior.noise(v), first) and len(made) == 1


def test_the_encoding_table_gives_the_encodings_as_computed():
    prior = g.LearnedPrior(16)
    for time in (torch.tensor([[0, 5, -1]]), torch.arange(-1, 299).reshape(3, -1), torch.tensor([[7, 1000]])):
        for dtype in (torch.float32, torch.float64):
            assert torch.equal(prior.encodings(time, dtype), positional_encoding(time, 16).to(dtype))


def test_without_autograd_the_neighbourhood_is_the_hard_union_of_the_draws():
    torch.manual_seed(0)
    logits = torch.randn(3, 4, 6, requires_grad=True)
    mask = torch.rand(3, 4, 6) < 0.3
    mask[1, 2] = True  # a vertex with no earlier vertex to link to
    logits_masked = logits.masked_fill(mask, float("-inf"))
    noise = torch.randn(3, 4, 6, 5)
    with_grad = straight_through_topk(logits_masked, noise)
    with torch.no_grad():
        without = straight_through_topk(logits_masked, noise)
    assert torch.equal(with_grad.detach(), without)
    assert set(without.unique().tolist()) <= {0.0, 1.0}
    picked = (logits_masked[..., None] + noise).argmax(dim=2)  # (B, T, K)
    allowed = torch.isfinite(logits_masked).any(dim=-1)  # (B, T): rows with an edge to draw
    assert allowed.any() and not allowed[1, 2]
    for b, t in allowed.nonzero().tolist():
        assert set(without[b, t].nonzero().flatten().tolist()) == set(picked[b, t].tolist())
    assert (without[~allowed] == 0).all()


@pytest.mark.parametrize("obs_size", [None, 3])
def test_phi_over_the_candidate_pairs_alone_is_phi_over_every_pair(obs_size):
    """Where few pairs are candidates (episodes that begin inside the segment, short stored
    episodes), phi is evaluated on the candidate pairs alone: the same logits and gradients as
    over every (new, earlier) pair, and -inf where no edge is allowed."""
    torch.manual_seed(0)
    B, M, T = 3, 30, 12
    time = torch.arange(M).expand(B, M).clone()
    episode = torch.zeros(B, M, dtype=torch.long)
    episode[0, 20:], time[0, 20:] = 1, torch.arange(10)  # row 0: an episode begins inside the segment
    episode[1, :10], time[1, :10] = -1, -1  # row 1: empty slots before its episode
    episode[2, 25:], time[2, 25:] = 1, torch.arange(5)
    # in float64, so that the two ways' different orders of summation do not show
    obs = torch.randn(B, M, 3, dtype=torch.float64, requires_grad=True)
    v = g.core.graph.Vertices(obs, time, episode, T, torch.arange(B), torch.zeros(B, dtype=torch.long))
    prior = g.LearnedPrior(8, k=2, obs_size=obs_size).double()
    density = v.candidates().float().mean().item()
    assert 0 < density < 0.5  # the sparse case, by the prior's own default
    results = []
    for below in (0.0, 1.0):  # every pair; the candidates alone
        prior.gather_below = below
        logit = prior.logits(v)
        prior.zero_grad()
        obs.grad = None
        logit.masked_fill(~v.candidates(), 0).mul(torch.linspace(-1, 1, M, dtype=torch.float64)).sum().backward()
        grad = None if obs.grad is None else obs.grad.clone()
        results.append((logit.detach(), grad, [p.grad.clone() for p in prior.parameters()]))
    (a, ga, pa), (b, gb, pb) = results
    assert torch.equal(torch.isinf(a), ~v.candidates()) and torch.equal(torch.isinf(b), ~v.candidates())
    finite = v.candidates()
    torch.testing.assert_close(a[finite], b[finite], rtol=0, atol=1e-12)
    if obs_size:  # phi reads the observations: their gradients agree too
        torch.testing.assert_close(ga, gb, rtol=0, atol=1e-12)
        assert ga.abs().sum() > 0
    else:
        assert ga is None and gb is None
    for x, y in zip(pa, pb):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-12)
    assert all(x.abs().sum() > 0 for x in pa)
