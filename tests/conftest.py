import pytest
import torch

import gcmlite as g


def all_priors(obs_size: int):
    """One of every prior (the learned one included), for invariants that hold for all."""
    return {
        "empty": g.EmptyPrior(),
        "dense": g.DensePrior(),
        "dense_self": g.DensePrior(self_edges=True),
        "temporal": g.TemporalPrior((1, 2)),
        "temporal_far": g.TemporalPrior((3, 5)),
        "spatial": g.SpatialPrior(1.0, slice(0, 2)),
        "spatial_ahead": g.SpatialPrior(1.0, slice(0, 2), query=lambda o: o[..., :2] + o[..., 2:4]),
        "latent_cos": g.LatentPrior(None, 0.6, "cosine"),
        "latent_l2": g.LatentPrior(torch.nn.Linear(obs_size, 3), 1.5, "l2"),
        "identity": g.IdentityPrior(lambda o: (o[..., 2] > 0).long(), ignore=None),
        "learned": g.LearnedPrior(16, k=3),
        "learned_obs": g.LearnedPrior(8, k=2, obs_size=obs_size),
        "union": g.TemporalPrior(1) | g.LearnedPrior(8, k=2) | g.SpatialPrior(0.8, [0, 1]),
        "vertex": g.VertexPrior(lambda V: torch.arange(0, len(V) - 1, 2)),
    }


PRIOR_NAMES = list(all_priors(4))


@pytest.fixture(params=PRIOR_NAMES)
def prior_name(request):
    return request.param


def episode_batch(B=3, T=14, F=4, seed=0):
    """Random observations with episode starts inside the segment for some rows."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, F, generator=gen)
    start = torch.zeros(B, T, dtype=torch.bool)
    start[:, 0] = True
    if B > 1:
        start[1, T // 2] = True
    if B > 2:
        start[2, T // 4] = start[2, (5 * T) // 7] = True
    return x, start
