"""The invariants of GCM: step-at-a-time = parallel, causality, dense = sparse, episode
boundaries, gradients, and the call shape."""
import pytest
import torch

import gcmlite as g
from conftest import all_priors, episode_batch

FORMS = ["dense", "sparse"]


def make(prior_name, form="dense", aggregation="sum", F=4, H=6, **kw):
    torch.manual_seed(1)
    return g.GCM(F, H, all_priors(F)[prior_name], aggregation=aggregation, form=form, **kw)


@pytest.mark.parametrize("form", FORMS)
def test_step_equals_parallel(prior_name, form):
    gcm = make(prior_name, form)
    x, start = episode_batch()
    s0 = gcm.initial_state(3)
    y, final = gcm(x, s0, start)
    state, steps = s0, []
    for t in range(x.shape[1]):
        y_t, state = gcm(x[:, t:t + 1], state, start[:, t:t + 1])
        steps.append(y_t)
    torch.testing.assert_close(torch.cat(steps, 1), y, atol=1e-5, rtol=1e-5)
    assert torch.equal(state.length, final.length)
    for a, b in zip(state.z, final.z):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("split", [1, 5, 9])
def test_segment_on_saved_state_equals_parallel(prior_name, split):
    gcm = make(prior_name)
    x, start = episode_batch()
    s0 = gcm.initial_state(3)
    y, _ = gcm(x, s0, start)
    y1, mid = gcm(x[:, :split], s0, start[:, :split])
    y2, _ = gcm(x[:, split:], mid.detach(), start[:, split:])
    torch.testing.assert_close(torch.cat([y1, y2], 1), y, atol=1e-5, rtol=1e-5)


def test_causality(prior_name):
    """b_t does not change when any o_j with j > t changes."""
    gcm = make(prior_name)
    x, start = episode_batch()
    s0 = gcm.initial_state(3)
    y, _ = gcm(x, s0, start)
    for t in [0, 4, 9]:
        x2 = x.clone()
        x2[:, t + 1:] = torch.randn_like(x2[:, t + 1:]) * 3
        y2, _ = gcm(x2, s0, start)
        torch.testing.assert_close(y2[:, :t + 1], y[:, :t + 1], atol=1e-6, rtol=1e-6)
        assert not torch.allclose(y2[:, t + 1:], y[:, t + 1:])  # the perturbation is visible later


@pytest.mark.parametrize("aggregation", ["sum", "mean", "max"])
def test_dense_equals_sparse_gcm(prior_name, aggregation):
    x, start = episode_batch()
    dense, sparse = make(prior_name, "dense", aggregation), make(prior_name, "sparse", aggregation)
    sparse.load_state_dict(dense.state_dict())
    s0 = dense.initial_state(3)
    yd, _ = dense(x, s0, start)
    ys, _ = sparse(x, s0, start)
    torch.testing.assert_close(yd, ys, atol=1e-5, rtol=1e-5)
    # and the gradients agree too (the learned prior's straight-through ones included)
    gd = torch.autograd.grad(yd.square().sum(), list(dense.parameters()), allow_unused=True)
    gs = torch.autograd.grad(ys.square().sum(), list(sparse.parameters()), allow_unused=True)
    for a, b in zip(gd, gs):
        if a is None or b is None:
            assert a is None and b is None
        else:
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("form", FORMS)
def test_no_edge_crosses_an_episode_boundary(prior_name, form):
    gcm = make(prior_name, form)
    x, start = episode_batch()
    v, _ = g.core.graph.build_vertices(gcm.initial_state(3), x, start)
    n = gcm.neighbourhoods(v)
    e = n if isinstance(n, g.Edges) else g.core.priors.dense_to_edges(n)
    if e.weight is not None:
        keep = e.weight != 0
        e = g.Edges(e.batch[keep], e.query[keep], e.key[keep])
    label = torch.cumsum(start.long(), 1)  # (B, T) episode of each step, computed independently
    assert torch.equal(label[e.batch, e.key], label[e.batch, e.query])
    assert (e.key <= e.query).all() and (prior_name == "dense_self" or (e.key < e.query).all())
    if prior_name in ("dense", "temporal"):
        assert len(e) > 0


def test_edges_are_reported_in_episode_steps():
    gcm = make("temporal")
    x, start = episode_batch()
    e = gcm.edges(x, gcm.initial_state(3), start)
    # row 2 has episodes of lengths 3, 7 and 4: {t-1, t-2} gives 0+1+2 edges, 0+1+(2*5) and 0+1+2*2
    assert (e.batch == 2).sum() == (1 + 2) + (1 + 2 * 5) + (1 + 2 * 2)
    assert set((e.query - e.key).tolist()) == {1, 2}
    assert e.query.max() == 13 and e.key.min() == 0
    assert e.episode[e.batch == 2].unique().tolist() == [0, 1, 2]


def test_the_first_start_flag_on_an_empty_state_changes_nothing():
    """gcm(x) and gcm(x, gcm.initial_state(B)) give the same learned edges and beliefs."""
    gcm = make("learned")
    x, start = episode_batch()
    s0 = gcm.initial_state(3)
    no_flag = start.clone()
    no_flag[:, 0] = False
    y1, st1 = gcm(x, s0, start)
    y2, st2 = gcm(x, s0, no_flag)
    torch.testing.assert_close(y1, y2)
    assert torch.equal(st1.episode, st2.episode)


def test_state_keeps_only_the_current_episode():
    gcm = make("dense")
    x, start = episode_batch()
    _, state = gcm(x, None, start)
    assert state.length.tolist() == [14, 7, 4]
    assert state.num_slots == 14
    # the stored observations are the inputs of each row's last episode, right-aligned
    for b, L in enumerate(state.length.tolist()):
        torch.testing.assert_close(state.z[0][b, -L:], x[b, -L:])
    assert state.episode.tolist() == [0, 1, 2]


def test_new_episode_forgets_the_old_one():
    """A start flag makes the next belief independent of everything before it."""
    gcm = make("dense")
    x, _ = episode_batch(B=1, T=6)
    _, state = gcm(x, None)
    fresh_start = torch.ones(1, 1, dtype=torch.bool)
    y_after, _ = gcm(x[:, :1], state, fresh_start)
    y_alone, _ = gcm(x[:, :1], None)
    torch.testing.assert_close(y_after, y_alone)


def test_state_indexing_and_concat_round_trip():
    gcm = make("learned")
    x, start = episode_batch()
    _, state = gcm(x, gcm.initial_state(3), start)
    parts = [state[i] for i in range(3)]
    assert parts[2].num_slots == 4  # rows trim their empty slots
    back = g.GraphState.concat(parts)
    nxt = torch.randn(3, 2, 4)
    y1, _ = gcm(nxt, state)
    y2, _ = gcm(nxt, back)
    torch.testing.assert_close(y1, y2)
    assert state.detach().z[1].requires_grad is False


def test_output_shape_and_state_grows_by_t():
    gcm = g.GCM(5, 7, g.TemporalPrior((1, 2)))
    y, s = gcm(torch.randn(2, 9, 5))
    assert y.shape == (2, 9, 7)
    assert [z.shape for z in s.z] == [(2, 9, 5), (2, 9, 7)]
    y, s = gcm(torch.randn(2, 1, 5), s)
    assert s.length.tolist() == [10, 10]


def test_flat_gcm_has_one_graph_layer():
    """FlatLocal: the second GNN layer replaced by a fully connected one."""
    flat = g.GCM(4, 6, g.TemporalPrior(1), num_layers=2, num_graph_layers=1)
    assert len(flat.graph_layers) == 1 and len(flat.dense_layers) == 1
    x = torch.randn(1, 5, 4)
    y, s = flat(x)
    assert len(s.z) == 1
    # receptive field: with one graph layer b_t sees o_{t-1} but not o_{t-2}
    x2 = x.clone()
    x2[:, 2] += 1
    y2, _ = flat(x2)
    assert torch.allclose(y2[:, 4], y[:, 4]) and not torch.allclose(y2[:, 3], y[:, 3])
    deep = g.GCM(4, 6, g.TemporalPrior(1))
    y, _ = deep(x)
    y2, _ = deep(x2)
    assert not torch.allclose(y2[:, 4], y[:, 4])


def test_auto_form_choice():
    long, short = torch.randn(1, 1000, 2), torch.randn(1, 10, 2)
    s0 = g.GCM(2, 4).initial_state(1)
    v_long = g.core.graph.build_vertices(s0, long, torch.zeros(1, 1000, dtype=torch.bool))[0]
    v_short = g.core.graph.build_vertices(s0, short, torch.zeros(1, 10, dtype=torch.bool))[0]
    temporal = g.GCM(2, 4, g.TemporalPrior((1, 2)))
    assert isinstance(temporal.neighbourhoods(v_long), g.Shifts)
    assert isinstance(temporal.neighbourhoods(v_short), g.Shifts)
    bounded = g.GCM(2, 4, g.TemporalPrior(1) | g.EmptyPrior())  # sparse-native, no shifted face
    assert isinstance(bounded.neighbourhoods(v_long), g.Edges)
    assert isinstance(bounded.neighbourhoods(v_short), torch.Tensor)
    assert isinstance(g.GCM(2, 4, g.DensePrior()).neighbourhoods(v_long), torch.Tensor)


@pytest.mark.parametrize("prior_name", ["temporal", "temporal_far"])
@pytest.mark.parametrize("aggregation", ["sum", "mean", "max"])
@pytest.mark.parametrize("rows", [3, 1])  # with episode starts inside the segment, and without
def test_shifted_form_equals_dense(prior_name, aggregation, rows):
    x, start = episode_batch(B=rows)
    dense, shifted = make(prior_name, "dense", aggregation), make(prior_name, "shifted", aggregation)
    shifted.load_state_dict(dense.state_dict())
    s0 = dense.initial_state(rows)
    yd, _ = dense(x, s0, start)
    ys, _ = shifted(x, s0, start)
    torch.testing.assert_close(yd, ys, atol=1e-5, rtol=1e-5)
    gd = torch.autograd.grad(yd.square().sum(), list(dense.parameters()))
    gs = torch.autograd.grad(ys.square().sum(), list(shifted.parameters()))
    for a, b in zip(gd, gs):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    # one step at a time on a short stored past (fewer stored columns than the look-back)
    state, steps = s0, []
    for t in range(x.shape[1]):
        y_t, state = shifted(x[:, t:t + 1], state, start[:, t:t + 1])
        steps.append(y_t)
    torch.testing.assert_close(torch.cat(steps, 1), yd, atol=1e-5, rtol=1e-5)


def test_shifted_form_needs_a_temporal_prior():
    with pytest.raises(ValueError, match="DensePrior has no shifted form"):
        g.GCM(2, 4, g.DensePrior(), form="shifted")(torch.randn(1, 3, 2))


@pytest.mark.parametrize("prior_name", ["temporal", "dense", "learned", "spatial"])
def test_gradcheck_through_gcm(prior_name):
    gcm = make(prior_name, aggregation="mean").double()
    x, start = episode_batch(B=2, T=6, F=4)
    x = x.double().requires_grad_()
    s0 = gcm.initial_state(2)
    # The spatial prior's edges depend on x but are piecewise constant; keep x away from the
    # radius so finite differences do not cross an edge boundary.
    assert torch.autograd.gradcheck(lambda x: gcm(x, s0, start)[0], (x,), eps=1e-6, atol=1e-5)


def test_gradcheck_through_gcm_parameters():
    gcm = make("temporal", aggregation="max").double()
    x, start = episode_batch(B=2, T=5)
    x = x.double()
    w = gcm.graph_layers[1].neighbour.weight
    params = dict(gcm.named_parameters())

    def g_fn(weight):
        p = {**params, "graph_layers.1.neighbour.weight": weight}
        return torch.func.functional_call(gcm, p, (x, None, start))[0]

    assert torch.autograd.gradcheck(g_fn, (w.detach().clone().requires_grad_(),), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("aggregation", ["sum", "mean", "max"])
@pytest.mark.parametrize("form", ["auto", "dense", "sparse"])
@pytest.mark.parametrize("stored", [False, True])
def test_no_start_flags_is_every_flag_false(prior_name, aggregation, form, stored):
    """gcm(x, state) with start=None is gcm(x, state, all False): the same beliefs, gradients and
    state, from an empty memory (state=None, the whole-episode pass) and from a stored one whose
    rows hold episodes of different lengths (so some of its slots are empty)."""
    gcm = make(prior_name, form, aggregation)
    x, start = episode_batch()
    state = None
    if stored:
        with torch.no_grad():
            _, state = gcm(x, gcm.initial_state(3), start)
    results = []
    for flags in (None, torch.zeros(3, x.shape[1], dtype=torch.bool)):
        torch.manual_seed(5)  # state=None: the learned prior's noise seeds are drawn afresh
        gcm.zero_grad()
        y, out = gcm(x * 0.7, state, flags)
        (y * torch.linspace(-1, 2, y.numel()).view_as(y)).sum().backward()
        grads = [p.grad.clone() for p in gcm.parameters() if p.grad is not None]
        results.append((y.detach(), grads, out))
    (y1, g1, s1), (y2, g2, s2) = results
    torch.testing.assert_close(y1, y2, atol=1e-6, rtol=1e-6)
    assert len(g1) == len(g2)
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-6)
    for name in ("length", "seed", "episode"):
        assert torch.equal(getattr(s1, name), getattr(s2, name)), name
    for a, b in zip(s1.z, s2.z):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-6)
