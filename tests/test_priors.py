"""Each prior's neighbourhoods on small hand-made episodes."""
import pytest
import torch

import gcmlite as g
from conftest import all_priors
from gcmlite.core.graph import build_vertices
from gcmlite.core.priors import edges_to_dense


def vertices(x, start=None):
    x = torch.as_tensor(x, dtype=torch.float32)
    if x.dim() == 2:
        x = x[None]
    B, T, F = x.shape
    if start is None:
        start = torch.zeros(B, T, dtype=torch.bool)
        start[:, 0] = True
    state = g.GCM(F, 2).initial_state(B)
    return build_vertices(state, x, start)[0]


def neighbours(prior, x, start=None, row=0):
    """{t: sorted neighbours} in 0-based steps, from the dense face; also checks the sparse face."""
    v = vertices(x, start)
    d = prior.dense(v)
    s = edges_to_dense(prior.sparse(v), tuple(d.shape))
    assert torch.equal(d != 0, s != 0), "dense and sparse faces disagree"
    return {t: torch.nonzero(d[row, t]).flatten().tolist() for t in range(d.shape[1])}


EPISODE = [[0.0, 0.0, 1.0], [0.1, 0.0, 2.0], [3.0, 0.0, 1.0], [3.0, 0.2, 3.0], [0.0, 0.1, 2.0]]


def test_empty():
    assert all(n == [] for n in neighbours(g.EmptyPrior(), EPISODE).values())


def test_dense_has_no_self_edges_unless_asked():
    assert neighbours(g.DensePrior(), EPISODE) == {0: [], 1: [0], 2: [0, 1], 3: [0, 1, 2], 4: [0, 1, 2, 3]}
    assert neighbours(g.DensePrior(self_edges=True), EPISODE)[2] == [0, 1, 2]


@pytest.mark.parametrize("offsets, expected", [
    ((1,), {0: [], 1: [0], 2: [1], 3: [2], 4: [3]}),
    ((1, 2), {0: [], 1: [0], 2: [0, 1], 3: [1, 2], 4: [2, 3]}),
    ((3,), {0: [], 1: [], 2: [], 3: [0], 4: [1]}),
])
def test_temporal(offsets, expected):
    assert neighbours(g.TemporalPrior(offsets), EPISODE) == expected


def test_temporal_restarts_with_each_episode():
    start = torch.tensor([[True, False, False, True, False]])
    assert neighbours(g.TemporalPrior((1, 2)), EPISODE, start) == {0: [], 1: [0], 2: [0, 1], 3: [], 4: [3]}


def test_spatial_links_within_radius():
    # positions: (0,0) (0.1,0) (3,0) (3,0.2) (0,0.1)
    assert neighbours(g.SpatialPrior(0.5, slice(0, 2)), EPISODE) == {0: [], 1: [0], 2: [], 3: [2], 4: [0, 1]}
    assert neighbours(g.SpatialPrior(0.5, lambda o: o[..., :2]), EPISODE)[4] == [0, 1]


def test_spatial_is_per_episode_not_per_batch():
    """Another row's positions (another environment) change nothing in this row."""
    near = torch.tensor(EPISODE)
    far = near + 100.0
    alone = neighbours(g.SpatialPrior(0.5, [0, 1]), near)
    batched = neighbours(g.SpatialPrior(0.5, [0, 1]), torch.stack([near, far]))
    batched_far = neighbours(g.SpatialPrior(0.5, [0, 1]), torch.stack([near, far]), row=1)
    assert alone == batched == batched_far


def test_latent_cosine_links_similar_vertices():
    x = [[1.0, 0.0], [0.0, 1.0], [0.9, 0.1], [-1.0, 0.0], [0.1, 0.9]]
    n = neighbours(g.LatentPrior(None, 0.2, "cosine"), x)
    assert n == {0: [], 1: [], 2: [0], 3: [], 4: [1]}  # similar directions only; the opposite never
    far = neighbours(g.LatentPrior(None, 1.9, "cosine"), x)
    assert far[3] == [1]  # o_1 is orthogonal (distance 1); o_0 and o_2 are nearly opposite (~2)


def test_latent_l2_with_an_encoder():
    enc = lambda o: 10 * o[..., :1]  # noqa: E731 - only the first feature, scaled
    x = [[0.0, 5.0], [0.05, -5.0], [1.0, 0.0]]
    assert neighbours(g.LatentPrior(enc, 1.0, "l2"), x) == {0: [], 1: [0], 2: []}


def test_identity_with_different_readers_and_ignore():
    # feature 0: value seen at the pointer, feature 1: value of the face-up card (-1: none)
    x = [[3, -1], [5, -1], [2, 3], [7, 5], [5, -1], [1, 5]]
    prior = g.IdentityPrior(a=0, b=1, ignore=-1)
    assert neighbours(prior, x) == {0: [], 1: [], 2: [0], 3: [1], 4: [], 5: [1, 4]}
    assert neighbours(g.IdentityPrior(1), x)[4] == [0, 1]  # a = b, -1 matches -1 without ignore
    assert neighbours(g.IdentityPrior(1, ignore=-1), x)[4] == []


def test_union_is_the_or_of_the_parts():
    a, b = g.TemporalPrior(1), g.SpatialPrior(0.5, [0, 1])
    union = neighbours(a | b, EPISODE)
    na, nb = neighbours(a, EPISODE), neighbours(b, EPISODE)
    assert union == {t: sorted(set(na[t]) | set(nb[t])) for t in na}
    assert len((a | b | g.EmptyPrior()).priors) == 3  # unions flatten


def test_vertex_prior_like_the_papers_appendix():
    class MedicalPrior(g.VertexPrior):
        """Link to the vertices where the medication (feature 0) changed."""
        def neighbours(self, V):
            meds = V[:-1, 0]
            changed = torch.ones_like(meds, dtype=torch.bool)
            changed[1:] = meds[1:] != meds[:-1]
            return torch.where(changed)

    x = [[1, 0], [1, 0], [2, 0], [2, 0], [3, 0], [3, 0]]
    assert neighbours(MedicalPrior(), x) == {0: [], 1: [0], 2: [0], 3: [0, 2], 4: [0, 2], 5: [0, 2, 4]}


def test_vertex_prior_rejects_indices_outside_the_past():
    bad = g.VertexPrior(lambda V: torch.tensor([len(V) - 1]))  # o_t itself is not in its past
    with pytest.raises(ValueError, match=r"must lie in \[0, 0\) \(the past of vertex 0\)"):
        neighbours(bad, EPISODE)


def test_gcm_refuses_a_prior_that_links_to_the_future():
    class Future(g.Prior):
        def dense(self, v):
            return torch.ones(v.obs.shape[0], v.num_new, v.num_columns, dtype=torch.bool)

    with pytest.raises(ValueError, match="not in the new vertex's past"):
        g.GCM(3, 4, Future())(torch.randn(1, 4, 3))
    with pytest.raises(ValueError, match="not in the new vertex's past"):
        g.GCM(3, 4, Future(), form="sparse")(torch.randn(1, 4, 3))

    class TooFarBack(g.TemporalPrior):  # claims look-backs that the episode does not have
        def shifts(self, v):
            return g.Shifts(self.offsets, torch.ones(v.obs.shape[0], v.num_new, len(self.offsets), dtype=torch.bool))

    with pytest.raises(ValueError, match="not in the new vertex's past"):
        g.GCM(3, 4, TooFarBack(2))(torch.randn(1, 4, 3))

    class FarSighted(g.SpatialPrior):  # a subclass of a prior GCM trusts is checked again
        def dense(self, v):
            return torch.ones(v.obs.shape[0], v.num_new, v.num_columns, dtype=torch.bool)

    with pytest.raises(ValueError, match="not in the new vertex's past"):
        g.GCM(3, 4, FarSighted(1.0, [0, 1]))(torch.randn(1, 4, 3))
    with pytest.raises(ValueError, match="not in the new vertex's past"):  # and so is a union with it
        g.GCM(3, 4, g.TemporalPrior(1) | Future())(torch.randn(1, 4, 3))


def test_gcm_trusts_only_its_own_priors_to_be_causal(monkeypatch):
    """The built-in priors' edges are causal by construction (masked by the candidates, or
    look-backs within the episode), so GCM does not check them again; anything else it checks."""
    import gcmlite.core.gcm as gcm_module

    checked = []
    monkeypatch.setattr(gcm_module, "check_causal", lambda n, v, name: checked.append(name))
    x = torch.randn(2, 5, 4)
    for name, prior in all_priors(4).items():
        checked.clear()
        g.GCM(4, 3, prior)(x)
        trusted = name != "vertex"  # a user's function
        assert (not checked) == trusted, name
    checked.clear()
    g.GCM(4, 3, g.TemporalPrior(1) | g.SpatialPrior(0.5, [0, 1]))(x)
    assert not checked


@pytest.mark.parametrize("name", ["learned", "learned_obs"])
def test_the_learned_priors_edges_pass_the_causality_check_gcm_skips(name):
    """GCM trusts the learned prior to be causal: on segments over stored episodes, with
    episodes that begin inside the segment and empty slots, with and without autograd, both
    faces keep to each new vertex's past within its episode, as check_causal asks."""
    from gcmlite.core.gcm import check_causal
    from gcmlite.core.graph import build_vertices

    torch.manual_seed(3)
    prior = all_priors(4)[name]
    gcm = g.GCM(4, 3, prior)
    x0 = torch.randn(3, 6, 4)
    start0 = torch.zeros(3, 6, dtype=torch.bool)
    start0[:, 0] = True
    start0[1, 4] = True
    _, state = gcm(x0, gcm.initial_state(3), start0)
    x = torch.randn(3, 7, 4, requires_grad=True)
    start = torch.zeros(3, 7, dtype=torch.bool)
    start[0, 2] = start[2, 0] = start[2, 5] = True
    for grad in (True, False):
        with torch.set_grad_enabled(grad):
            v, _ = build_vertices(state, x, start)
            for face in ("dense", "sparse"):
                n = prior(v, face)
                check_causal(n, v, name)  # raises on an edge outside the past
                if face == "dense":
                    assert ((n != 0) & ~v.candidates()).sum() == 0 and (n != 0).any()


def test_prior_options_are_checked():
    with pytest.raises(ValueError, match="offsets must be positive integers"):
        g.TemporalPrior((0, 1))
    with pytest.raises(ValueError, match="unknown distance 'cos'"):
        g.LatentPrior(None, 0.5, "cos")
    with pytest.raises(ValueError, match="radius must be >= 0"):
        g.SpatialPrior(-1.0, [0])
    with pytest.raises(TypeError, match="prior must be a gcmlite Prior"):
        g.GCM(3, 4, prior=lambda v: None)
    with pytest.raises(NotImplementedError, match="must override dense"):
        neighbours(g.Prior(), EPISODE)


def test_spatial_distances_are_exact_on_long_episodes():
    """Pairs at the radius stay linked however long the episode (no matmul rounding)."""
    steps = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    cells = torch.cumsum(steps[torch.randint(0, 4, (60,), generator=torch.Generator().manual_seed(0))], 0)
    walk = 3.0 + 0.2 * cells  # a lattice walk of 0.2 m steps, each point rounded to float32
    mask = g.SpatialPrior(0.2, slice(0, 2)).dense(vertices(walk))[0]
    exact = (cells[:, None] - cells[None]).norm(dim=-1) <= 1  # the lattice's own distances, in cells
    assert torch.equal(mask, exact.tril(-1))


def test_vertex_prior_rejects_fractional_indices():
    with pytest.raises(ValueError, match="must be integers; got dtype torch.float32"):
        neighbours(g.VertexPrior(lambda V: torch.tensor([0.7]) if len(V) > 1 else []), EPISODE)


def test_spatial_links_pairs_at_exactly_the_radius_whatever_the_float_rounding():
    # A walk of 0.25 m steps at multiples of 30 degrees, stored in float32 as the navigation
    # world stores positions: consecutive points are exactly 0.25 m apart, and two steps on
    # the same heading exactly 0.5 m, but float32 rounding puts some distances just above.
    import math

    import numpy as np
    rng = np.random.default_rng(0)
    heading = np.repeat(rng.integers(12, size=100), 2) * math.radians(30)  # every heading twice
    xy = np.cumsum(0.25 * np.stack([np.cos(heading), np.sin(heading)], -1), axis=0) + [3.7, -5.1]
    x = torch.tensor(xy, dtype=torch.float32)
    gaps = (x[1:] - x[:-1]).norm(dim=-1)
    assert (gaps > 0.25).any()  # the rounding this test is about happens
    near = neighbours(g.SpatialPrior(0.25, slice(0, 2)), x)
    assert all(t - 1 in near[t] for t in range(1, len(x)))
    far = neighbours(g.SpatialPrior(0.5, slice(0, 2)), x)
    assert all(t - 2 in far[t] for t in range(3, len(x), 2))  # t-2, t-1, t on one heading
    # and a pair clearly beyond the radius stays unlinked
    assert neighbours(g.SpatialPrior(0.2499, slice(0, 2)), x)[1] == []


def test_the_causal_mask_is_made_once_per_call_and_shared_by_every_prior():
    gcm = g.GCM(2, 4, g.TemporalPrior((1,)))
    _, state = gcm(torch.randn(2, 3, 2))
    start = torch.tensor([[False, True, False, False], [False] * 4])
    v, _ = build_vertices(state, torch.randn(2, 4, 2), start)
    mask = v.candidates()
    assert v.candidates() is mask and v.candidates(self_edges=True) is v.candidates(True)
    fresh, _ = build_vertices(state, v.new_obs, start)
    assert torch.equal(mask, fresh._causal_mask(False))
    assert torch.equal(v.candidates(True), fresh._causal_mask(True))
    # a new vertex is its own candidate only when asked, and never a later one's
    new_vs_new = lambda m: m[:, :, -4:].diagonal(dim1=1, dim2=2)  # (B, T): vertex t with itself
    assert not new_vs_new(mask).any() and new_vs_new(v.candidates(True)).all()


def test_spatial_with_a_query_links_what_lies_around_the_point_it_names():
    """query=f: vertex t links to the earlier vertices within c of f(o_t), not of p(o_t).
    Features: x, y, and a direction (dx, dy); the query is the point one unit along it."""
    walk = [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, -1.0, 0.0], [3.0, 0.0, -1.0, 0.0], [2.0, 0.0, 1.0, 0.0]]
    ahead = g.SpatialPrior(0.1, [0, 1], query=lambda o: o[..., :2] + o[..., 2:4])
    # 1 looks back at 0's place; 2 looks at (2, 0), where nothing stood before; 3 looks at 2's
    assert neighbours(ahead, walk) == {0: [], 1: [0], 2: [], 3: [2]}
    # the query defaults to the position itself: the paper's prior
    same = g.SpatialPrior(1.0, [0, 1], query=[0, 1])
    assert neighbours(same, walk) == neighbours(g.SpatialPrior(1.0, [0, 1]), walk)


def test_spatial_refuses_a_query_of_another_shape():
    walk = torch.zeros(1, 3, 4)
    with pytest.raises(ValueError, match=r"query returned shape \(1, 3, 3\); expected \(1, 3, 2\)"):
        neighbours(g.SpatialPrior(0.5, [0, 1], query=[0, 1, 2]), walk)
